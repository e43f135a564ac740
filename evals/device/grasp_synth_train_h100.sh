# One device call that uses the GPU and the host's cores at once (issues 10 and 4). With the C MuJoCo filter the
# synthesizer's rounds are almost all CPU physics (2026-12-22 on the H100: 23.3 s of GPU synthesis against 248.8 s of
# physics over four rounds, docs/data.md), so the GPU trains grasp_multidex meanwhile:
# * synthesis: evals/device/synth_h100.sh with the C MuJoCo filter (`--sim mujoco --allocation fixed`, WORKERS
#   processes, ROUND candidates per object and round, SYNTH_ARGS on top, default "--objects seen": the training
#   objects) continues the default dataset's shards (runs/data/multidex_like/parts; on a fresh machine setup.sh seeds
#   them from assets/grasps_multidex_like) for SYNTH_S seconds;
# * training: PRESET (default cpu) for TRAIN_S seconds into CKPT (resumed when there), on a snapshot of the dataset
#   as the call starts (DATA, else the shipped assets/grasps_multidex_like/grasps.npz), TRAIN_ARGS on top (default
#   "--data.max_penetration_mm 10").
# SYNTH_S defaults to 360: the dataset assembly after the synthesis (penetration of every validated grasp) also
# takes minutes.
# Evaluate in the next call on the same warm machine: `TRAIN_S=0 CKPT=... bash evals/device/grasp_multidex_h100.sh`.
# Carry [".whl", ".objbundle"] (plus "runs/data/multidex_like/parts" to continue newer shards than the shipped ones).
# Returns in $OUT what synth_h100.sh returns (parts.tgz, stats.json, grasp_data.json, synth.log, xla_cache.tgz),
# plus grasp_metrics.jsonl and ckpt.tgz (the latest checkpoint, when under 16 MB).
set -x
source evals/device/setup.sh || exit 1
[ -n "$SDJAX_OBJECT_BUNDLE" ] || { echo "carry .objbundle (python evals/device/make_carry.py)"; exit 1; }
TRAIN_S=${TRAIN_S:-420}; WORKERS=${WORKERS:-13}; ROUND=${ROUND:-32}
PRESET=${PRESET:-cpu}; CKPT=${CKPT:-runs/grasp_h100}; DATA=${DATA:-runs/data/multidex_like/grasps.npz}
TRAIN_ARGS=${TRAIN_ARGS-"--data.max_penetration_mm 10"}
export XLA_PYTHON_CLIENT_PREALLOCATE=false  # two processes on the GPU
# the synthesis rewrites runs/data/multidex_like/grasps.npz when it ends: train on a copy
mkdir -p runs/data/snapshot
if [ -f "$DATA" ]; then cp "$DATA" runs/data/snapshot/grasps.npz; else cp assets/grasps_multidex_like/grasps.npz runs/data/snapshot/; fi
python3 -m sdjax.cli.train --exp grasp_multidex --preset $PRESET --data.dataset runs/data/snapshot/grasps.npz \
  --out $CKPT --train.time_limit_s $TRAIN_S --train.steps 1000000 --train.log_every 200 --no-progress --resume \
  $TRAIN_ARGS 2>&1 | grep --line-buffered -v -i warn | sed -u 's/^/[train] /' &
SYNTH_S=${SYNTH_S:-360} SYNTH_ARGS="--sim mujoco --allocation fixed --round-size $ROUND --workers $WORKERS ${SYNTH_ARGS-"--objects seen"}" \
  bash evals/device/synth_h100.sh
wait
cp $CKPT/metrics.jsonl $OUT/grasp_metrics.jsonl
# the latest checkpoint too, when it fits $OUT's 16 MiB per file (the cpu preset's does), for evaluations at home
LAST=$(ls $CKPT/checkpoints | sort -n | tail -1)
tar czf /tmp/ckpt.tgz -C $CKPT metrics.jsonl checkpoints/$LAST && [ $(stat -c %s /tmp/ckpt.tgz) -lt 16000000 ] && cp /tmp/ckpt.tgz $OUT/
true
