# One device call: synthesise the pose_scenes rooms (built-in body, default 24 rooms = 20 train + 4 unseen test),
# train pose_scenes for a wall-clock budget, evaluate K samples per test room with and without guidance, and
# write docs/results/pose_scenes.json + docs/results_human.md (copied to $OUT); GUIDE selects the guidance step
# ("sdjax": the physical-unit step, 5 cm / 0.05 rad at most, with joint bounds, the default; "paper": the paper's
# step). With SWEEP_SAMPLES > 0 the paper's and sdjax's steps are then compared on the same keys
# (pose_guidance_sweep.json).
# Usage (device tool): bash evals/device/pose_h100.sh   with carry [".whl"]; TRAIN_S / SAMPLES override the budget.
set -x
source evals/device/setup.sh || exit 1
TRAIN_S=${TRAIN_S:-240}
SAMPLES=${SAMPLES:-1000}
GUIDE=${GUIDE:-sdjax}
SWEEP_SAMPLES=${SWEEP_SAMPLES:-250}
SDJAX_STEP="--guide-units physical --guide-mode div_var --scale 0.5 --contact-weight 0.15 --guide-joint-bounds"
[ "$GUIDE" = paper ] && SDJAX_STEP=""
python3 -m sdjax.cli.train --exp pose_scenes --out runs/pose_scenes --train.time_limit_s $TRAIN_S \
  --train.steps 200000 --train.log_every 200 --no-progress --resume 2>&1 | grep -v Warning
cp runs/pose_scenes/metrics.jsonl $OUT/pose_metrics.jsonl
python3 -m sdjax.cli.eval --exp pose_scenes --ckpt runs/pose_scenes --samples $SAMPLES --sample-batch 250 --results \
  $SDJAX_STEP 2>&1 | grep -v Warning
cp docs/results/pose_scenes.json docs/results_human.md runs/pose_scenes/eval.json $OUT/
if [ "$SWEEP_SAMPLES" -gt 0 ]; then
  python3 evals/pose_guidance_sweep.py --ckpt runs/pose_scenes --samples $SWEEP_SAMPLES --setting paper \
    --setting units=physical,mode=div_var,scale=0.5,contact=0.15,joints=bounded \
    --setting units=physical,mode=div_var,scale=0.5,contact=0.3,joints=bounded 2>&1 | grep -v Warning
  cp docs/results/pose_guidance_sweep.json docs/results_human.md $OUT/
fi
