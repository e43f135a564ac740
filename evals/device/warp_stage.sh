# A staging call for MuJoCo Warp on the device machine (warp-lang is ~82 MB compressed even without its CPU-kernel
# compiler, more than one call carries beside the wheels). Build the parts here:
# `python evals/device/make_carry.py --warp-only` (.wp1/ 58 MiB, .wp2/ 20 MiB). Then, while the machine stays warm
# (it is given back ~30 s after a call):
#   run(carry=[".wp1"], command="bash evals/device/warp_stage.sh")
#   run(carry=[".wp2", ".whl"], command="bash evals/device/warp_h100.sh")   # or any script that sources setup.sh
# setup.sh copies a carried part to /root/wp too and unpacks the parts once both are there. Parts are kept in
# /root/wp, outside the working tree.
mkdir -p /root/wp
for d in .wp*/; do
  [ -f "$d/warp.tar.xz.part" ] && cp "$d/warp.tar.xz.part" "/root/wp/${d%/}.part"
done
ls -la /root/wp
