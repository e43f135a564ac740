# One device call: synthesise the 61 path scenes (14 processes), train path_scenes for a wall-clock budget,
# evaluate every test path with DDIM 10 and 10 guidance steps per DDIM step (GUIDE_STEPS; A* is kept from the CPU
# run on the same episodes: --no-astar).
# Usage (device tool): bash evals/device/path_h100.sh  with carry [".whl"]; TRAIN_S, TABLES ("a4,a5") override.
set -x
source evals/device/setup.sh || exit 1
export SDJAX_WORKERS=${SDJAX_WORKERS:-14}
TRAIN_S=${TRAIN_S:-270}; TABLES=${TABLES:-}; PRESET=${PRESET:-device}; GUIDE_STEPS=${GUIDE_STEPS:-10}
python3 -m sdjax.cli.train --exp path_scenes --preset $PRESET --out runs/path_scenes --train.time_limit_s $TRAIN_S \
  --train.steps 200000 --train.log_every 200 --no-progress --resume 2>&1 | grep -v Warning | tail -8
cp runs/path_scenes/metrics.jsonl $OUT/path_metrics.jsonl
python3 evals/path_ablation.py --ckpt runs/path_scenes --tables "$TABLES" --method ddim --ddim-steps 10 --guide-steps $GUIDE_STEPS --batch-size 0 \
  --no-astar 2>&1 | grep -v Warning
cp docs/results/path_scenes.json docs/results_path.md $OUT/
