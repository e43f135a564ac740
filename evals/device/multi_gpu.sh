# One device call (issue 9) for a multi-GPU kind (nvidia-h100-x2/x4/x8 or nvidia-h200-x2/x4/x8), carry [".whl"]
# (the mujoco / mujoco-mjx / trimesh wheels of evals/device/setup.sh):
#   bash evals/device/multi_gpu.sh
# 1. training throughput of grasp_multidex (the real model, 128 samples per GPU per step) on 1, 2, 4, 8 GPUs (capped
#    at the GPUs present; the 1-GPU baseline in the same call) and the loss check (3 steps, sharded vs one GPU);
# 2. MJX grasp-test throughput (EVAL_PER_DEVICE grasps per GPU, protocol scenediffuser) on the same counts and the
#    verdict check (every row of the sharded batch vs the same grasp on one GPU);
# 3. both merged by GPU count (bench_multi_gpu.py --combine; each part keeps its own 1-GPU baseline) into
#    docs/results/bench_multi_gpu.json, and docs/performance.md regenerated. All three files land in $OUT, with logs.
# Each part is its own process with its own timeout, so a slow MJX compilation cannot lose the training rows.
# Compilation dominates (training: one program per count plus one per equality check, 8 in all for 1,2,4,8; MJX:
# one per count, 70-180 s each on the CPU, unmeasured on GPUs), so the safe plan is two calls on the warm machine:
#   PART=train bash evals/device/multi_gpu.sh      then      PART=eval bash evals/device/multi_gpu.sh
# (the second finds runs/multi_gpu/train.json and merges both); or merge the two files from $OUT here with
#   python evals/bench_multi_gpu.py --combine train.json eval.json && python evals/render_performance.py
# Knobs: COUNTS (1,2,4,8), PART (all|train|eval), TRAIN_TIMEOUT / EVAL_TIMEOUT (s; 270 each with PART=all, else 540),
# EVAL_PER_DEVICE (256; 1024 fills an H100 better, but at the 67-79 k env-steps/s DESIGN.md measured for a 20-iteration
# Shadow hand on one H100, a 1024-grasp run of
# 5000 steps would take over a minute per count), TRAIN_ARGS / EVAL_ARGS (extra options of bench_multi_gpu.py).
set -x
source evals/device/setup.sh || exit 1
nvidia-smi -L
COUNTS=${COUNTS:-1,2,4,8}; PART=${PART:-all}
if [ "$PART" = all ]; then T_DEF=270; else T_DEF=540; fi
TRAIN_TIMEOUT=${TRAIN_TIMEOUT:-$T_DEF}; EVAL_TIMEOUT=${EVAL_TIMEOUT:-$T_DEF}
EVAL_PER_DEVICE=${EVAL_PER_DEVICE:-256}
W=runs/multi_gpu; mkdir -p $W
if [ "$PART" = all ] || [ "$PART" = train ]; then
  timeout $TRAIN_TIMEOUT python3 evals/bench_multi_gpu.py --gpus $COUNTS --skip-eval --out $W/train.json \
    $TRAIN_ARGS 2>&1 | grep -v Warning | tee $OUT/multi_gpu_train_log.txt
  cp $W/train.json $OUT/ 2>/dev/null
fi
if [ "$PART" = all ] || [ "$PART" = eval ]; then
  timeout $EVAL_TIMEOUT python3 evals/bench_multi_gpu.py --gpus $COUNTS --skip-train --eval-per-device $EVAL_PER_DEVICE \
    --eval-repeats 1 --out $W/eval.json $EVAL_ARGS 2>&1 | grep -v Warning | tee $OUT/multi_gpu_eval_log.txt
  cp $W/eval.json $OUT/ 2>/dev/null
fi
RES=docs/results/bench_multi_gpu.json
python3 evals/bench_multi_gpu.py --combine $W/train.json $W/eval.json --out $RES && cp $RES $OUT/
python3 evals/render_performance.py && cp docs/performance.md $OUT/
true
