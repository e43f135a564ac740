# A staging call for MuJoCo Warp on the device machine (warp-lang is ~100 MB compressed, more than one call
# carries). Build the parts here: `python evals/device/make_carry.py --warp-only` (.wp1/, .wp2/). Then, while the
# machine stays warm (it is given back ~30 s after a call), one call per part:
#   run(carry=[".wp1"], command="bash evals/device/warp_stage.sh")
#   run(carry=[".wp2"], command="bash evals/device/warp_stage.sh")
# and then a call that sources evals/device/setup.sh (evals/device/warp_h100.sh), which unpacks the parts once all
# are staged. Parts are kept in /root/wp, outside the working tree.
mkdir -p /root/wp
for d in .wp*/; do
  [ -f "$d/warp.tar.xz.part" ] && cp "$d/warp.tar.xz.part" "/root/wp/${d%/}.part"
done
ls -la /root/wp
