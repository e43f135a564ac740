# One device call: MJX grasp-test throughput of the scenediffuser preset and of variants with cheaper simulation
# settings (issue 3), each beside C MuJoCo verdicts on the host's cores: per variant, the agreement of its MJX and
# C MuJoCo verdicts with C MuJoCo's under the preset (bench_grasp_eval.py, agreement_with_preset_*).
# Carry [".whl"]. VARIANTS: comma-separated protocol specs (sdjax.sim.get_protocol), run in order; BATCHES the MJX
# batch sizes; BENCH_S the time limit. Returns in $OUT: bench_grasp_eval.json (docs/results, merged), variants.log.
set -x -o pipefail
source evals/device/setup.sh || exit 1
VARIANTS=${VARIANTS:-scenediffuser,scenediffuser:substeps=4,scenediffuser:substeps=4:mjx_max_geom_pairs=6}
BATCHES=${BATCHES:-4096}; BENCH_S=${BENCH_S:-540}
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv
timeout $BENCH_S python3 evals/bench_grasp_eval.py --backends mujoco,mjx --protocols $VARIANTS --batches $BATCHES \
  --workers 16 --agreement-size 64 --max-seconds $BENCH_S --out docs/results/bench_grasp_eval.json 2>&1 \
  | grep -v -i "warn" | tee $OUT/variants.log
cp docs/results/bench_grasp_eval.json $OUT/
true
