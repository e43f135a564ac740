# One device call: evaluate a carried path_scenes checkpoint (CKPT, default runs/path_cpu_full: the CPU-trained
# cpu_full model, step 4000 only, 12 MB) on every test path with DDIM 10 + 10 guidance steps per DDIM step, so the
# GPU time of the headline setting is measured on the same model as the CPU headline. The 61 scenes are synthesised
# on the host's cores first (deterministic, byte-identical to the local cache). Optional tail: SYNTH_S > 0 also runs
# the MJX grasp-synthesis benchmark (issue 10).
# Usage (device tool): bash evals/device/path_eval_h100.sh  with carry [".whl", "runs/path_cpu_full"].
set -x
source evals/device/setup.sh || exit 1
export SDJAX_WORKERS=${SDJAX_WORKERS:-14}
CKPT=${CKPT:-runs/path_cpu_full}; GUIDE_STEPS=${GUIDE_STEPS:-10}; SYNTH_S=${SYNTH_S:-0}
python3 evals/path_ablation.py --ckpt $CKPT --tables "" --method ddim --ddim-steps 10 --guide-steps $GUIDE_STEPS \
  --max-episodes 0 --batch-size 0 --no-astar 2>&1 | grep -v Warning
cp docs/results/path_scenes.json docs/results_path.md $OUT/
if [ "$SYNTH_S" -gt 0 ]; then
  timeout $SYNTH_S python3 evals/bench_synth.py --batch 1024 --sim mjx --batches 2 --objects cube_medium cylinder_small \
    2>&1 | grep -v Warning
  cp docs/results/grasp_data.json $OUT/ 2>/dev/null
fi
true
