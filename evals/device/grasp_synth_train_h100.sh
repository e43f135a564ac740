# One device call that uses the GPU and the host's cores at once (issues 10 and 4). With the C MuJoCo filter the
# synthesizer's rounds are almost all CPU physics (2026-12-22 on the H100: 0.5 s of GPU synthesis against 57-68 s of
# physics a round, docs/data.md), so the GPU trains grasp_multidex meanwhile:
# * synthesis: `sdjax-synth --preset multidex_like --sim mujoco --allocation fixed` continues the default dataset's
#   shards (runs/data/multidex_like/parts; on a fresh machine setup.sh seeds them from assets/grasps_multidex_like)
#   for SYNTH_S seconds with WORKERS C MuJoCo processes, ROUND candidates per object and round, SYNTH_ARGS on top
#   (default "--objects seen": the training objects);
# * training: PRESET (default cpu) for TRAIN_S seconds into CKPT (resumed when there), on a snapshot of the dataset
#   as the call starts (DATA, else the shipped assets/grasps_multidex_like/grasps.npz), TRAIN_ARGS on top (default
#   "--data.max_penetration_mm 10").
# The dataset assembly after the synthesis took ~100 s for 6,144 candidates on the H100 host, hence SYNTH_S 360.
# Evaluate in the next call on the same warm machine: `TRAIN_S=0 CKPT=... bash evals/device/grasp_multidex_h100.sh`.
# Carry [".whl", ".objbundle"] (plus "runs/data/multidex_like/parts" to continue newer shards than the shipped ones).
# Returns in $OUT: parts.tgz (every shard; also saved every minute), stats.json, synth_bench.json (the steady-state
# rate, evals/bench_synth.py --from-stats), synth.log, grasp_metrics.jsonl.
set -x
source evals/device/setup.sh || exit 1
[ -n "$SDJAX_OBJECT_BUNDLE" ] || { echo "carry .objbundle (python evals/device/make_carry.py)"; exit 1; }
SYNTH_S=${SYNTH_S:-360}; TRAIN_S=${TRAIN_S:-420}; WORKERS=${WORKERS:-13}; ROUND=${ROUND:-32}
PRESET=${PRESET:-cpu}; CKPT=${CKPT:-runs/grasp_h100}; DATA=${DATA:-runs/data/multidex_like/grasps.npz}
SYNTH_ARGS=${SYNTH_ARGS-"--objects seen"}; TRAIN_ARGS=${TRAIN_ARGS-"--data.max_penetration_mm 10"}
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv
export XLA_PYTHON_CLIENT_PREALLOCATE=false  # two processes on the GPU
# the synthesis rewrites runs/data/multidex_like/grasps.npz when it ends: train on a copy
mkdir -p runs/data/snapshot
if [ -f "$DATA" ]; then cp "$DATA" runs/data/snapshot/grasps.npz; else cp assets/grasps_multidex_like/grasps.npz runs/data/snapshot/; fi
python3 -m sdjax.cli.train --exp grasp_multidex --preset $PRESET --data.dataset runs/data/snapshot/grasps.npz \
  --out $CKPT --train.time_limit_s $TRAIN_S --train.steps 1000000 --train.log_every 200 --no-progress --resume \
  $TRAIN_ARGS 2>&1 | grep --line-buffered -v -i warn | sed -u 's/^/[train] /' &
TR=$!
( set +x; while sleep 60; do [ -d runs/data/multidex_like/parts ] && tar czf $OUT/parts.tgz.tmp -C runs/data/multidex_like parts \
    && mv $OUT/parts.tgz.tmp $OUT/parts.tgz; done ) &
SAVER=$!
python3 -m sdjax.cli.synth --preset multidex_like --out runs/data/multidex_like --resume --no-progress --sim mujoco \
  --allocation fixed --round-size $ROUND --workers $WORKERS --time-budget $SYNTH_S $SYNTH_ARGS 2>&1 \
  | grep --line-buffered -v -i warn | grep --line-buffered -v '^ *$' | tee -a $OUT/synth.log | sed -u 's/^/[synth] /'
kill $SAVER
tar czf $OUT/parts.tgz -C runs/data/multidex_like parts
cp runs/data/multidex_like/stats.json $OUT/
python3 evals/bench_synth.py --from-stats runs/data/multidex_like/stats.json --out $OUT/synth_bench.json 2>&1 | grep -v -i warn
wait $TR
cp $CKPT/metrics.jsonl $OUT/grasp_metrics.jsonl
true
