# One device call (or the tail of one): MJX grasp-test throughput (issue 3) and grasp synthesis throughput
# (issue 10) on the GPU. BENCH_S / SYNTH_S bound each part; PROTOCOLS, BATCHES choose the benchmark rows
# (each (protocol, batch) pair is one MJX compile, tens of seconds on a GPU).
set -x
source evals/device/setup.sh || exit 1
BENCH_S=${BENCH_S:-300}; SYNTH_S=${SYNTH_S:-110}
PROTOCOLS=${PROTOCOLS:-scenediffuser,strict}; BATCHES=${BATCHES:-1024,4096,8192}
# a budget of 0 skips that part (``timeout 0`` would mean no limit at all)
if [ "$BENCH_S" -gt 0 ]; then
  timeout $BENCH_S python3 evals/bench_grasp_eval.py --backends mjx --protocols $PROTOCOLS --batches $BATCHES \
    --max-seconds $((BENCH_S * 3 / 4)) --out docs/results/bench_grasp_eval.json 2>&1 | grep -v Warning
  cp docs/results/bench_grasp_eval.json $OUT/
fi
if [ "$SYNTH_S" -gt 0 ]; then
  timeout $SYNTH_S python3 evals/bench_synth.py --batch 1024 --sim mjx --batches 2 --objects cube_medium cylinder_small \
    2>&1 | grep -v Warning
  cp docs/results/grasp_data.json $OUT/ 2>/dev/null
fi
true
