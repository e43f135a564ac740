# One device call: the MJX noslip post-solver (sdjax.sim._mjx_noslip) on the GPU, issue 3: the per-step cost of a
# batch-4096 step with and without it (evals/grasp_step_profile.py), then MJX grasp tests/s and verdict agreement
# with C MuJoCo (the host's cores) under the noslip protocols (evals/bench_grasp_eval.py). PROFILE_S / BENCH_S /
# RIGID_S bound each part (0 skips it); RIGID_S runs scenediffuser_rigid (40 substeps + noslip) at batch RIGID_BATCH.
set -x
source evals/device/setup.sh || exit 1
PROFILE_S=${PROFILE_S:-200}; BENCH_S=${BENCH_S:-300}; RIGID_S=${RIGID_S:-0}; RIGID_BATCH=${RIGID_BATCH:-1024}
if [ "$PROFILE_S" -gt 0 ]; then
  timeout $PROFILE_S python3 evals/grasp_step_profile.py --batch 4096 --steps 50 \
    --protocol scenediffuser:noslip_iterations=10 --variants protocol,noslip,noslip_unrolled 2>&1 | grep -v Warning
  cp docs/results/grasp_step_profile.json $OUT/
fi
if [ "$BENCH_S" -gt 0 ]; then
  timeout $BENCH_S python3 evals/bench_grasp_eval.py --backends mujoco,mjx --protocols scenediffuser:noslip_iterations=10 \
    --batches 4096 --workers 16 --agreement-size 64 --max-seconds $((BENCH_S - 20)) \
    --out docs/results/bench_grasp_noslip.json 2>&1 | grep -v Warning
  cp docs/results/bench_grasp_noslip.json $OUT/ 2>/dev/null
fi
if [ "$RIGID_S" -gt 0 ]; then
  timeout $RIGID_S python3 evals/bench_grasp_eval.py --backends mujoco,mjx --protocols scenediffuser_rigid \
    --batches $RIGID_BATCH --workers 16 --agreement-size 64 --max-seconds $((RIGID_S - 20)) \
    --out docs/results/bench_grasp_noslip.json 2>&1 | grep -v Warning
  cp docs/results/bench_grasp_noslip.json $OUT/ 2>/dev/null
fi
true
