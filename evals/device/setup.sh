# Source on the device machine (no mujoco there): installs the carried wheels (.whl/, plus optional extra folders
# .whl_*/ such as .whl_arm/ with ompl, see docs/performance.md) into /tmp/site and puts sdjax on the path.
# A carried compact object bundle .objbundle/ (python -m sdjax.data.objects --export-bundle .objbundle --compact)
# becomes $SDJAX_OBJECT_BUNDLE. Usage: `source evals/device/setup.sh`
# every traced command (the scripts run under set -x) carries the seconds since its script started, so a call cut off
# by its limit still shows how long setup, training and each stage took
export PS4='+ [${SECONDS} s] '
# an xz tarball on stdin unpacked into the folder $1 (the site tarball below, the warp-lang parts further down)
untar_xz() {
  python3 -c "import lzma, sys, tarfile; tarfile.open(fileobj=lzma.open(sys.stdin.buffer), mode='r|').extractall(sys.argv[1])" "$1"
}
# installed once per set of wheels: a script sourced after another in the same call (grasp_chain_h100.sh) skips it;
# /tmp/site/.sdjax_wheels holds the md5 of what was installed there
WHEELS=$(ls .whl/*.whl .whl_*/*.whl 2>/dev/null)
INSTALLED=$(cat /tmp/site/.sdjax_wheels 2>/dev/null)
if [ -z "$WHEELS" ] && [ -f .whlxz/site.tar.xz ]; then
  # .whlxz/site.tar.xz (python evals/device/make_carry.py --site): the same wheels installed and packed as one
  # tar.xz (half their size)
  SITE_MD5=$(md5sum < .whlxz/site.tar.xz)
  if [ "$INSTALLED" != "$SITE_MD5" ]; then
    rm -rf /tmp/site && mkdir -p /tmp/site && untar_xz /tmp/site < .whlxz/site.tar.xz || return 1
    echo "$SITE_MD5" > /tmp/site/.sdjax_wheels
    echo "unpacked .whlxz/site.tar.xz into /tmp/site"
  fi
elif [ -z "$WHEELS" ] && [ -n "$INSTALLED" ]; then
  # a later call on the same warm machine may carry none (to make room for other carries) and reuses /tmp/site
  echo "no wheels carried: using those installed in /tmp/site by an earlier call"
elif [ "$INSTALLED" != "$(echo $WHEELS | md5sum)" ]; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site \
    $WHEELS || return 1
  echo $WHEELS | md5sum > /tmp/site/.sdjax_wheels
fi
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 SDJAX_CACHE=$PWD/runs/cache
# XLA programs persist in runs/cache/jax (ignored, so it stays on a warm machine): a second call that runs the same
# programs (a resumed synthesis, an eval after training) skips their compiles.
export JAX_COMPILATION_CACHE_DIR=$PWD/runs/cache/jax JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=2
[ -d .objbundle ] && export SDJAX_OBJECT_BUNDLE=$PWD/.objbundle
# MuJoCo Warp (warp-lang): parts carried now or staged in earlier calls (evals/device/warp_stage.sh) are unpacked
# into /tmp/site_warp once both are there.
for d in .wp*/; do [ -f "$d/warp.tar.xz.part" ] && mkdir -p /root/wp && cp "$d/warp.tar.xz.part" "/root/wp/${d%/}.part"; done
if [ ! -d /tmp/site_warp/warp ] && [ -f /root/wp/.wp1.part ] && [ -f /root/wp/.wp2.part ]; then
  mkdir -p /tmp/site_warp && cat /root/wp/.wp1.part /root/wp/.wp2.part | untar_xz /tmp/site_warp
fi
[ -d /tmp/site_warp/warp ] && export PYTHONPATH=$PYTHONPATH:/tmp/site_warp
mkdir -p runs/cache
# the shipped shards of the default dataset seed synthesis on a fresh machine (a carried or warm-machine
# runs/data/multidex_like/parts wins); training on the default path falls back to the shipped grasps.npz by itself
if [ ! -d runs/data/multidex_like/parts ] && [ -d assets/grasps_multidex_like/parts ]; then
  mkdir -p runs/data/multidex_like && cp -r assets/grasps_multidex_like/parts runs/data/multidex_like/
fi
python3 -c "import jax, mujoco; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)"
