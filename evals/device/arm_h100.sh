# One device call (<= 9 min) for the Franka arm task (issue 5): generate data with the host's CPU cores, train
# arm_franka (preset device) on the GPU for a wall-clock budget while the OMPL baseline solves the test problems on
# the CPU cores, then roll out all 40 unseen scenes x 64 cases in MJX and write the results under $OUT.
#
# Carry: .whl (mujoco, mujoco-mjx, trimesh, websockets, gymnasium-robotics) and .whl_arm (ompl-2.0.1 cp312, 4.6 MB:
# `pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp
#  --platform manylinux2014_x86_64 -d .whl_arm ompl==2.0.1`) and runs/cache/panda (the extracted Panda assets,
# `cp -r ~/.cache/sdjax/panda runs/cache/panda`, 0.7 MB). Budgets: GEN_S, TRAIN_S (s), SAMPLER=ddpm|ddim, DDIM_STEPS,
# GOAL_INNER (goal-guide steps per denoising step, --guidance-inner; 3 with DDIM_STEPS=10 keeps DDPM 30's reach).
# COMPACT (--compact-segment, default 25: arrived episodes leave the batch between 25-step segments; 0: one program),
# COMPACT_FACTOR (--compact-factor, default 4; 8 compiles fewer batch sizes), COMPACT_MIN (--compact-min, default -1);
# EVAL_ARGS: more sdjax-eval flags for both evaluations, e.g. "--compact-precompile".
# CKPT=runs/<dir> (carried) skips training and evaluates that checkpoint on the same 40 x 64 cases (its data.* settings
# are pointed at the generated data); OMPL_CASES (default CASES) solves the first OMPL_CASES problems of each scene.
# Local logic test (CPU, tiny): ARM_LOCAL=1 PATH=.venv/bin:$PATH OUT=/tmp/out GEN_S=.. TRAIN_S=.. CASES=2
#   DATA_ARGS="--n-scenes 3 --n-train-scenes 1 ..." TRAIN_ARGS="--model.d_model 32 ..." bash evals/device/arm_h100.sh
# Returns: arm_eval_h100.json (the sdjax-eval record), arm_ompl_h100.json, arm_franka.json + results_arm.md (the
# repo's docs files with the H100 run merged in), arm_metrics.jsonl, arm_data_desc.json, arm_log.txt.
set -x
T0=$SECONDS
if [ -z "$ARM_LOCAL" ]; then source evals/device/setup.sh || exit 1; else export SDJAX_CACHE=$PWD/runs/cache; fi
GEN_S=${GEN_S:-150}; TRAIN_S=${TRAIN_S:-170}; WORKERS=${WORKERS:-15}; OMPL_WORKERS=${OMPL_WORKERS:-12}
SAMPLER=${SAMPLER:-ddpm}; DDIM_STEPS=${DDIM_STEPS:-5}; GOAL_INNER=${GOAL_INNER:-1}; DATA=${DATA:-runs/fk2plan_dev}; CASES=${CASES:-64}
DATA_ARGS=${DATA_ARGS:-}; TRAIN_ARGS=${TRAIN_ARGS:-}; RUN=${CKPT:-${RUN:-runs/arm_dev}}; MAX_STEPS=${MAX_STEPS:-300}
OMPL_CASES=${OMPL_CASES:-$CASES}
python3 -c "import ompl" || { echo "ompl missing: add its cp312 wheel to .whl (see the header)"; exit 1; }
[ -f runs/cache/panda/robot.xml ] || { echo "carry runs/cache/panda (the extracted Panda assets)"; exit 1; }
# CPU-only jobs must not touch the GPU (each JAX process would preallocate most of its memory).
CPU_ENV="env JAX_PLATFORMS=cpu XLA_FLAGS=--xla_cpu_multi_thread_eigen=false"
# 1. Data: the 40 test scenes first (64 start/goal problems each, no planning), then train scenes until GEN_S.
# GEN_S=0 skips generation and uses a carried $DATA (e.g. the test scenes made on the CPU with
# `python -m sdjax.data.fk2plan --out runs/fk2plan_dev --preset device --test-only`, 29 s on the 2-core CPU; carry
# it without its parts/ folder, 4 MB).
if [ "$GEN_S" != 0 ]; then
  $CPU_ENV python3 -m sdjax.data.fk2plan --out $DATA --preset device --workers $WORKERS --time-limit-s $GEN_S $DATA_ARGS \
    2>&1 | grep -v -e '^Info:' -e '^Debug:' -e Warning | tail -3
fi
[ -f $DATA/desc.json ] || { echo "$DATA/desc.json missing: generate the data (GEN_S > 0) or carry it"; exit 1; }
cp $DATA/desc.json $OUT/arm_data_desc.json
echo "data done at $((SECONDS - T0)) s"
# 2. OMPL baseline on the same problems (CPU, in the background) while the GPU trains.
$CPU_ENV python3 evals/arm_eval.py ompl --data $DATA --n-train-scenes 160 --cases-per-scene $OMPL_CASES --time 2.0 \
  --workers $OMPL_WORKERS --out $OUT/arm_ompl_h100.json > $OUT/arm_ompl_log.txt 2>&1 &
OMPL_PID=$!
if [ -z "$CKPT" ]; then
  python3 -m sdjax.cli.train --exp arm_franka --preset device --out $RUN --train.time_limit_s $TRAIN_S \
    --data.data_dir $DATA --no-progress $TRAIN_ARGS 2>&1 | grep -v Warning | tail -3
  echo "training done at $((SECONDS - T0)) s"
fi
cp $RUN/metrics.jsonl $OUT/arm_metrics.jsonl
# 3. Closed-loop MJX evaluation of all 2560 cases in one batch (OMPL comes from step 2). PLAIN=0 skips it (with
# COL_SCALE set, only the collision-guided evaluation of 3b runs).
[ "${PLAIN:-1}" != 0 ] && python3 -m sdjax.cli.eval --exp arm_franka --ckpt $RUN --sim mjx --cases-per-scene $CASES --data.data_dir $DATA \
  --sampler $SAMPLER --ddim-steps $DDIM_STEPS --guidance-inner $GOAL_INNER --max-steps $MAX_STEPS --compact-segment ${COMPACT:-25} --compact-factor ${COMPACT_FACTOR:-4} --compact-min ${COMPACT_MIN:--1} $EVAL_ARGS --ompl-cases-per-scene 0 \
  --out $OUT/arm_eval_h100.json 2>&1 | grep -v Warning | tail -6
echo "eval done at $((SECONDS - T0)) s"
# 3b. Optional: the same cases with the scene-collision guide added (COL_SCALE, e.g. 1.0; COL_CHORD points of the
# segment from the current state to the PD target guided too, default 8, 0 for frames only; COL_INNER clipped guide
# steps per denoising step, default 8; COL_TMAX: the guide acts at t <= COL_TMAX only, default 2;
# COL_CLIP: each guide step moves a normalised joint by at most this, default 0.1; COL_RELAX=1 adds --collision-relax;
# COL_MARGIN: the clearance (m) below which a sphere is pushed out, default 0.015 (the CPU closed loop on 96
# problems: success 0.948, collision 0.031 with these defaults; 0.948 / 0.042 at t <= 5; 0.906 / 0.021 at t <= 5
# with a 0.03 m margin; docs/results_arm.md);
# evals/arm_plan_clearance.py measured these open-loop).
if [ -n "$COL_SCALE" ]; then
  python3 -m sdjax.cli.eval --exp arm_franka --ckpt $RUN --sim mjx --cases-per-scene $CASES --data.data_dir $DATA \
    --sampler $SAMPLER --ddim-steps $DDIM_STEPS --guidance-inner $GOAL_INNER --max-steps $MAX_STEPS --compact-segment ${COMPACT:-25} --compact-factor ${COMPACT_FACTOR:-4} --compact-min ${COMPACT_MIN:--1} $EVAL_ARGS --ompl-cases-per-scene 0 \
    --collision-scale $COL_SCALE --collision-chord ${COL_CHORD:-8} --collision-margin ${COL_MARGIN:-0.015} \
    --collision-inner ${COL_INNER:-8} --collision-t-max ${COL_TMAX:-2} --collision-clip ${COL_CLIP:-0.1} ${COL_RELAX:+--collision-relax} --out $OUT/arm_eval_h100_col.json 2>&1 | grep -v Warning | tail -6
  echo "collision-guided eval done at $((SECONDS - T0)) s"
fi
wait $OMPL_PID
tail -2 $OUT/arm_ompl_log.txt
RES=${RES:-docs/results/arm_franka.json}; MD=${MD:-docs/results_arm.md}
[ -f $OUT/arm_eval_h100.json ] && python3 evals/arm_eval.py merge $OUT/arm_eval_h100.json --ompl $OUT/arm_ompl_h100.json \
  --results $RES --markdown $MD
[ -f $OUT/arm_eval_h100_col.json ] && python3 evals/arm_eval.py merge $OUT/arm_eval_h100_col.json \
  --ompl $OUT/arm_ompl_h100.json --results $RES --markdown $MD
cp $RES $OUT/arm_franka.json
cp $MD $OUT/results_arm.md
echo "all done at $((SECONDS - T0)) s"
