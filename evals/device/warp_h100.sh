# One device call after the first warp-lang part is staged (evals/device/warp_stage.sh): MJX grasp-test throughput of
# the MuJoCo Warp implementation (GraspProtocol(mjx_impl="warp"), issue 3) at batches BATCHES, beside the JAX
# implementation's rows already in docs/results/bench_grasp_eval.json, with the agreement of its verdicts with
# C MuJoCo (WORKERS processes) on the benchmark's 64-grasp set. Carry: .wp2 and .whl. Budget: BENCH_S seconds.
# Returns bench_grasp_eval.json and bench_warp_log.txt in $OUT.
set -x
source evals/device/setup.sh || exit 1
python3 -c "import warp; print('warp', warp.__version__)" || { echo "warp missing: stage .wp1 first (warp_stage.sh), then carry .wp2"; exit 1; }
BENCH_S=${BENCH_S:-480}; BATCHES=${BATCHES:-1024,4096,8192}; WORKERS=${WORKERS:-16}; IMPLS=${IMPLS:-warp}
timeout $BENCH_S python3 evals/bench_grasp_eval.py --backends mujoco,mjx --protocols scenediffuser \
  --mjx-impls $IMPLS --batches $BATCHES --workers $WORKERS --agreement-size 64 --max-seconds $((BENCH_S * 3 / 4)) \
  --out docs/results/bench_grasp_eval.json 2>&1 | grep -v -e Warning -e "^Module " | tee $OUT/bench_warp_log.txt
cp docs/results/bench_grasp_eval.json $OUT/
true
