# One device call: synthesise the motion_scenes rooms (built-in body, default 24 rooms = 20 train + 4 unseen test,
# 60-frame walk / sit / rise / stand motions), train motion_scenes for a wall-clock budget, evaluate 20 samples per
# case with and without guidance, and write docs/results/motion_scenes.json + docs/results_human.md (copied to $OUT).
# Usage (device tool): bash evals/device/motion_h100.sh   with carry [".whl"]; TRAIN_S / SAMPLES / CASES / OBS
# override the budget, the samples per case, the cases per test room and the start-frame observation (true/false).
set -x
source evals/device/setup.sh || exit 1
TRAIN_S=${TRAIN_S:-240}
SAMPLES=${SAMPLES:-20}
CASES=${CASES:-8}
OBS=${OBS:-false}
python3 -m sdjax.cli.train --exp motion_scenes --out runs/motion_scenes --train.time_limit_s $TRAIN_S \
  --train.steps 200000 --train.log_every 200 --data.observation $OBS --no-progress --resume 2>&1 | grep -v Warning
cp runs/motion_scenes/metrics.jsonl $OUT/motion_metrics.jsonl
python3 -m sdjax.cli.eval --exp motion_scenes --ckpt runs/motion_scenes --samples $SAMPLES --cases-per-room $CASES \
  --results 2>&1 | grep -v Warning
cp docs/results/motion_scenes.json docs/results_human.md runs/motion_scenes/eval.json $OUT/
