# One device call (issue 4): train grasp_multidex on the default dataset for TRAIN_S seconds, then sample PER_OBJECT
# grasps per unseen object (64 x 10 = 640) with and without guidance (lambda LAMBDA, plus the lambdas of SWEEP for the
# success-against-penetration figure; SWEEP="" for none) and physics-test them: protocol scenediffuser in SIM,
# strict in STRICT_SIM. Both default to mujoco, a C MuJoCo pool on the host's cores: on 2026-12-21 it tested the
# 1,280 grasps in 32-38 s against MJX's 185 s plus 126 s of compiles, both with early exit (docs/results_grasp.md,
# "GPU device records"); SIM=mjx tests scenediffuser in MJX (strict in MJX runs in float64, slower still).
# Every setting's grasps share one physics call per protocol. The eval is bounded by EVAL_S seconds; it saves its
# record after the scenediffuser test (marked "partial"), so a cut-off run still returns that. TRAIN_S=0 skips
# training (evaluate CKPT, default runs/grasp_h100, as it is, e.g. on a warm machine after an earlier call trained it), EVAL_S=0
# the evaluation. On a cold machine, setup, data loading and the first compile took roughly 150 s before the
# training clock started (2026-12-21, judged from the output folder's time; that call's trace was lost), so keep
# TRAIN_S below the call's limit minus 200 s (2026-12-22, a cold H200: TRAIN_S=270 EVAL_S=170 with both protocols
# ran past the 600 s limit in the strict test, so keep TRAIN_S + EVAL_S within about 380 s on a cold machine
# and evaluate strict in a second call); a cut-off training keeps
# only its last checkpoint (every 1,500 steps, about 150 s). Writes
# docs/results/grasp_multidex.json + docs/results_grasp.md into $OUT (at home, `python evals/render_grasp.py`
# redraws docs/img/grasp_guidance_sweep.png from the json).
# Carry [".whl", ".objbundle", "runs/data/multidex_like/grasps.npz"] (the dataset: `sdjax-synth --preset
# multidex_like`, see evals/device/synth_h100.sh; the object clouds come from the bundle). To evaluate a model trained
# in an earlier call on a fresh machine (TRAIN_S=0): `python evals/device/make_carry.py --eval-only runs/grasp_h100`
# at home, carry [".whl", ".objbundle_unseen", "runs/grasp_h100_ema<step>"] (about 63 MB with the tree) and run
# `mv .objbundle_unseen .objbundle && CKPT=runs/grasp_h100_ema<step> TRAIN_S=0 ... bash evals/device/grasp_multidex_h100.sh`.
# PRESET (default cpu): the sdjax-train preset. On 2026-12-22 the two presets trained side by side for 420 s on the
# same 1,204 grasps (evals/device/grasp_train_pair_h100.sh): cpu's PointNet / d_model 256 x 1 network reached 31.4 %
# unguided success in C MuJoCo, h100's PointNet++ / 512 x 4 network (lr 3e-4) 9.4 % (docs/results_grasp.md).
# TRAIN_ARGS: more sdjax-train flags, e.g. "--data.max_penetration_mm 10" (docs/data.md). EVAL_ARGS: more
# sdjax-eval flags, e.g. "--mjx-impl warp" (MuJoCo Warp; stage warp-lang first, evals/device/warp_stage.sh), or
# "--refine-steps 60" (test-time refinement: on the CPU, 2026-12-22, it raised the same 320 samples of a CPU model
# from 24.4 % to 33.8 % success, docs/results_grasp.md; on the H100, 2026-12-23, 23.3 -> 29.4 % in 0.08 s for 640),
# or "--refine-steps 60 --rerank-scorer assets/grasp_scorer_squeeze.npz --rerank-k 32" (draw 32 per kept grasp, keep
# the scorer's best: 61.6 % unguided / 58.0 % guided on the H100 after TRAIN_S=450, 2026-12-23, against 55.6 / 50.3 %
# with assets/grasp_scorer.npz on the same candidates; docs/results_grasp.md).
# BOTH_SIMS=1: a second eval process alongside the MJX one tests the same grasps (same seed) under both protocols in
# C MuJoCo, a pool of MUJOCO_WORKERS processes on the host's cores (docs/results/grasp_multidex_mujoco.json); the
# MJX process then runs scenediffuser alone, and starts once the C MuJoCo process has sampled (so the two never
# sample on the GPU at once and the MJX sampling time is measured alone).
set -x
source evals/device/setup.sh || exit 1
[ -n "$SDJAX_OBJECT_BUNDLE" ] || { echo "carry .objbundle (python evals/device/make_carry.py)"; exit 1; }
TRAIN_S=${TRAIN_S:-300}; PER_OBJECT=${PER_OBJECT:-64}; LAMBDA=${LAMBDA:-0.1}; SWEEP=${SWEEP-0.0025,0.00625,0.02,0.5,1.0}
EVAL_S=${EVAL_S:-420}; SIM=${SIM:-mujoco}; STRICT_SIM=${STRICT_SIM:-mujoco}; BOTH_SIMS=${BOTH_SIMS:-0}; MUJOCO_WORKERS=${MUJOCO_WORKERS:-12}
DATA=${DATA:-runs/data/multidex_like/grasps.npz}; CKPT=${CKPT:-runs/grasp_h100}; PRESET=${PRESET:-cpu}
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv
[ "$TRAIN_S" -gt 0 ] && python3 -m sdjax.cli.train --exp grasp_multidex --preset $PRESET --data.dataset $DATA --out $CKPT \
  --train.time_limit_s $TRAIN_S --train.steps 200000 --train.log_every 200 --no-progress --resume $TRAIN_ARGS 2>&1 | grep --line-buffered -v -i warn
cp $CKPT/metrics.jsonl $OUT/grasp_metrics.jsonl
[ "$EVAL_S" -gt 0 ] || exit 0  # EVAL_S=0: train only
# the checkout's records are the CPU's: never send them back as this run's
rm -f docs/results/grasp_multidex.json docs/results/grasp_multidex_mujoco.json
# bring the (partial) records home every 15 s too, in case the call's own limit cuts the evaluation short
( set +x; while sleep 15; do for f in docs/results/grasp_multidex.json docs/results/grasp_multidex_mujoco.json; do
  [ -f $f ] && cp $f $OUT/; done; done ) &
SAVER=$!
# PROTOCOLS: the --protocol list (default "scenediffuser strict"; scenediffuser_rigid runs in C MuJoCo whatever SIM says)
PROTOCOLS="${PROTOCOLS:-scenediffuser strict} --strict-sim $STRICT_SIM"
T_EVAL0=$SECONDS  # the MJX process gets what is left of EVAL_S
if [ "$BOTH_SIMS" = 1 ]; then
  PROTOCOLS=scenediffuser SIM=mjx
  # memory on demand in both processes: sampling 640 grasps took a 30 GiB buffer, more than a 0.3 fraction
  XLA_PYTHON_CLIENT_PREALLOCATE=false timeout $EVAL_S python3 -m sdjax.cli.eval --exp grasp_multidex \
    --ckpt $CKPT --sim mujoco --workers $MUJOCO_WORKERS --protocol scenediffuser strict \
    --per-object $PER_OBJECT --guidance-scale $LAMBDA --guidance-sweep "$SWEEP" \
    --out docs/results/grasp_multidex_mujoco.json $EVAL_ARGS 2>&1 | grep --line-buffered -v -i warn \
    | sed -u 's/^/[mujoco] /' | tee /tmp/mujoco_eval.log &
  MJ=$!
  # wait until the C MuJoCo process has sampled (its first physics line), at most 120 s
  for i in $(seq 120); do grep -q "physics test" /tmp/mujoco_eval.log 2>/dev/null && break; sleep 1; done
fi
[ "$BOTH_SIMS" = 1 ] && export XLA_PYTHON_CLIENT_PREALLOCATE=false
timeout $((EVAL_S - SECONDS + T_EVAL0)) python3 -m sdjax.cli.eval --exp grasp_multidex --ckpt $CKPT \
  --sim $SIM --protocol $PROTOCOLS --per-object $PER_OBJECT --guidance-scale $LAMBDA --guidance-sweep "$SWEEP" \
  --out docs/results/grasp_multidex.json $EVAL_ARGS 2>&1 | grep --line-buffered -v -i warn
[ "$BOTH_SIMS" = 1 ] && wait $MJ
kill $SAVER
for f in docs/results/grasp_multidex.json docs/results/grasp_multidex_mujoco.json; do [ -f $f ] && cp $f $OUT/; done
[ -f docs/results/grasp_multidex.json ] && python3 evals/render_grasp.py && cp docs/results_grasp.md $OUT/
true
