# One device call: MJX grasp-test throughput (issue 3) of the presets (PROTOCOLS at BATCHES) and of protocol variants
# with cheaper simulation settings (VARIANTS at VARIANT_BATCHES, comma-separated specs for sdjax.sim.get_protocol,
# run in order), each beside C MuJoCo verdicts on the host's cores: per variant, the agreement of its MJX and C MuJoCo
# verdicts with C MuJoCo's under the preset (bench_grasp_eval.py, agreement_with_preset_*). BENCH_S bounds the whole.
# Carry [".whl"]. Returns in $OUT: bench_grasp_eval.json (docs/results, merged), variants.log.
set -x -o pipefail
source evals/device/setup.sh || exit 1
PROTOCOLS=${PROTOCOLS-scenediffuser}; BATCHES=${BATCHES:-4096,8192}  # PROTOCOLS= (empty): variants only
VARIANTS=${VARIANTS-scenediffuser:substeps=4}; VARIANT_BATCHES=${VARIANT_BATCHES:-4096}; BENCH_S=${BENCH_S:-540}
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv
T0=$(date +%s)
bench() {  # PROTOCOLS BATCHES SECONDS
  timeout $3 python3 evals/bench_grasp_eval.py --backends mujoco,mjx --protocols $1 --batches $2 --workers 16 \
    --agreement-size 64 --max-seconds $3 --out docs/results/bench_grasp_eval.json 2>&1 | grep -v -i "warn" \
    | tee -a $OUT/variants.log
}
RESERVE=0; [ -n "$VARIANTS" ] && RESERVE=${VARIANT_S:-100}  # seconds kept for the variants
[ -n "$PROTOCOLS" ] && bench $PROTOCOLS $BATCHES $((BENCH_S - RESERVE))
LEFT=$((BENCH_S - $(date +%s) + T0))
[ -n "$VARIANTS" ] && [ $LEFT -gt 60 ] && bench $VARIANTS $VARIANT_BATCHES $LEFT
cp docs/results/bench_grasp_eval.json $OUT/
true
