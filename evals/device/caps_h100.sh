# One device call: MJX contact caps on the GPU (issue 3): MJX run time per grasp test and verdicts, per cap setting
# G:K[:fb] (GraspProtocol.mjx_max_geom_pairs / mjx_max_contacts; -1 = none; :fb adds mjx_capsule_fallback; the
# first is the uncapped reference), on a 1-, a 4- and a 16-piece library object, beside C MuJoCo verdicts on the
# host's 16 cores.
# Carry [".whl", ".objbundle"]. PER grasps per object (a multiple of 4), CAPS the settings, CAPS_S the time limit.
# Returns in $OUT: grasp_contact_caps.json (docs/results, merged with the CPU rows), caps.log.
set -x -o pipefail
source evals/device/setup.sh || exit 1
PER=${PER:-256}; CAPS=${CAPS:--1:-1,-1:-1:fb,-1:64}; CAPS_S=${CAPS_S:-540}
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv
timeout $CAPS_S python3 evals/grasp_contact_caps.py --per-object $PER --caps=$CAPS --workers 16 \
  --out docs/results/grasp_contact_caps.json 2>&1 | grep -v -i "warn" | tee $OUT/caps.log
cp docs/results/grasp_contact_caps.json $OUT/
true
