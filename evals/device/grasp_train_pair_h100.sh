# One device call (issue 4): train two grasp_multidex configurations side by side on one GPU for TRAIN_S seconds
# each, so one call compares them (a batch-128 step of either network leaves most of an H100 idle, so the two share
# it). A: preset A_PRESET with A_ARGS into runs/grasp_a; B: preset B_PRESET with B_ARGS into runs/grasp_b. Both
# resume. GPU memory is allocated on demand in both processes.
# Evaluate afterwards on the same warm machine, e.g. for A:
#   TRAIN_S=0 CKPT=runs/grasp_a bash evals/device/grasp_multidex_h100.sh
# Carry [".whl", ".objbundle", DATA] (DATA defaults to runs/data/multidex_like/grasps.npz, which a synthesis call on
# the same warm machine leaves there). Returns the two metrics logs in $OUT (grasp_a_metrics.jsonl,
# grasp_b_metrics.jsonl).
set -x
source evals/device/setup.sh || exit 1
[ -n "$SDJAX_OBJECT_BUNDLE" ] || { echo "carry .objbundle (python evals/device/make_carry.py)"; exit 1; }
TRAIN_S=${TRAIN_S:-420}; DATA=${DATA:-runs/data/multidex_like/grasps.npz}
A_PRESET=${A_PRESET:-h100}; B_PRESET=${B_PRESET:-cpu}
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv
export XLA_PYTHON_CLIENT_PREALLOCATE=false
train() {  # name preset args...
  local name=$1 preset=$2; shift 2
  python3 -m sdjax.cli.train --exp grasp_multidex --preset $preset --data.dataset $DATA --out runs/grasp_$name \
    --train.time_limit_s $TRAIN_S --train.steps 1000000 --train.log_every 200 --no-progress --resume "$@" 2>&1 \
    | grep --line-buffered -v -i warn | sed -u "s/^/[$name] /"
  cp runs/grasp_$name/metrics.jsonl $OUT/grasp_${name}_metrics.jsonl
}
train a $A_PRESET $A_ARGS &
train b $B_PRESET $B_ARGS &
wait
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv
true
