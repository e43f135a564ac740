# One device call: build or continue the default grasp dataset `sdjax-synth --preset multidex_like` (issue 10).
# Carry [".whl", ".objbundle", "runs/data/multidex_like/parts"] (the parts folder once it exists; build the first
# two with `python evals/device/make_carry.py`). Resumable: each call continues the shards the last one brought
# back. SYNTH_S bounds the synthesis rounds (the dataset assembly and the strict backlog come after it), CHUNK is
# the MJX batch (one compile per piece bucket, ~40 s each on the H200; the 5 buckets compile side by side before
# round 1). Should the early-exit MJX stream fail, the rest of the budget runs with full rollouts (--no-mjx-stream).
# SYNTH_ARGS: more sdjax-synth flags, e.g. "--mjx-impl warp" (MuJoCo Warp filter; stage warp-lang first,
# evals/device/warp_stage.sh).
# Returns in $OUT: parts.tgz (every shard), stats.json, grasp_data.json (docs/results, with the steady-state rate),
# synth.log, xla_cache.tgz (the persistent XLA cache, see the end).
set -x -o pipefail
source evals/device/setup.sh || exit 1
SYNTH_S=${SYNTH_S:-450}; CHUNK=${CHUNK:-4096}
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv
T0=$(date +%s)
# bring the shards home every minute too, in case the call is cut short
( set +x; while sleep 60; do [ -d runs/data/multidex_like/parts ] && tar czf $OUT/parts.tgz.tmp -C runs/data/multidex_like parts \
    && mv $OUT/parts.tgz.tmp $OUT/parts.tgz; done ) &
SAVER=$!
synth() {
  python3 -m sdjax.cli.synth --preset multidex_like --out runs/data/multidex_like --resume --chunk $CHUNK \
    --no-progress --results docs/results/grasp_data.json $SYNTH_ARGS "$@" 2>&1 | grep --line-buffered -v -i "warn" | tee -a $OUT/synth.log
}
if ! synth --time-budget $SYNTH_S; then
  LEFT=$((SYNTH_S - $(date +%s) + T0))
  [ $LEFT -gt 150 ] && synth --time-budget $LEFT --no-mjx-stream
fi
kill $SAVER
python3 evals/bench_synth.py --from-stats runs/data/multidex_like/stats.json 2>&1 | grep -v -i warn
tar czf $OUT/parts.tgz -C runs/data/multidex_like parts
cp runs/data/multidex_like/stats.json docs/results/grasp_data.json $OUT/
# the compiled XLA programs, for the next session's first call on the same card (carry runs/cache/jax after
# `mkdir -p runs/cache && tar xzf xla_cache.tgz -C runs/cache`); left out when over $OUT's 16 MiB per file
tar czf /tmp/xla_cache.tgz -C runs/cache jax && [ $(stat -c %s /tmp/xla_cache.tgz) -lt 16000000 ] && cp /tmp/xla_cache.tgz $OUT/
true
