# One device call (issue 4): fine-tune a trained grasp_multidex model on the current dataset, then evaluate it.
# `sdjax-train --init-from INIT` starts from INIT's sampling weights (a sampling-only export works: make one with
# `python evals/device/make_carry.py --eval-only runs/grasp_h100`), keeps its network and data normalisation, and
# trains TRAIN_S seconds at LR on DATA (default runs/data/multidex_like/grasps.npz: on a warm machine, the dataset a
# synth_h100.sh call just assembled; else the shipped one). Then evals/device/grasp_multidex_h100.sh evaluates the
# result (EVAL_S, SWEEP, EVAL_ARGS as there; the guided and unguided grasps are saved), and
# evals/time_grasp_physics.py times the C MuJoCo physics of the 640 guided grasps stage by stage on the host's cores.
# Carry [".whl", ".objbundle", "INIT"] on a fresh machine; on a warm one that ran synth_h100.sh, INIT alone (the
# wheels in /tmp/site, .objbundle and runs/ stay). Returns in $OUT: ft_metrics.jsonl, ft_ema.tgz (a sampling-only
# copy of the fine-tuned model, under 16 MiB), the eval's grasp_multidex.json + results_grasp.md + grasps_eval.npz,
# grasp_physics_timing.json (TIMING=0: skip that stage).
set -x
source evals/device/setup.sh || exit 1
INIT=${INIT:-runs/grasp_h100_ema99210}; DATA=${DATA:-runs/data/multidex_like/grasps.npz}; OUTDIR=${OUTDIR:-runs/grasp_ft}
TRAIN_S=${TRAIN_S:-270}; LR=${LR:-1e-4}; PRESET=${PRESET:-cpu}
[ -f "$DATA" ] || DATA=assets/grasps_multidex_like/grasps.npz
python3 -m sdjax.cli.train --exp grasp_multidex --preset $PRESET --data.dataset $DATA --out $OUTDIR --init-from $INIT \
  --train.lr $LR --train.time_limit_s $TRAIN_S --train.steps 400000 --train.log_every 200 --no-progress --resume \
  $TRAIN_ARGS 2>&1 | grep --line-buffered -v -i warn | tail -n 20
cp $OUTDIR/metrics.jsonl $OUT/ft_metrics.jsonl
python3 -c "from sdjax.train import export_sampling_checkpoint as e; e('$OUTDIR', '${OUTDIR}_ema')" 2>&1 | grep -v -i warn
tar czf $OUT/ft_ema.tgz -C $(dirname $OUTDIR) $(basename ${OUTDIR})_ema
CKPT=${OUTDIR}_ema TRAIN_S=0 EVAL_ARGS="$EVAL_ARGS --save-grasps $OUT/grasps_eval.npz" bash evals/device/grasp_multidex_h100.sh
[ "${TIMING:-1}" = 1 ] && [ -f $OUT/grasps_eval.npz ] && python3 evals/time_grasp_physics.py $OUT/grasps_eval.npz --workers ${WORKERS:-16} \
  --out $OUT/grasp_physics_timing.json 2>&1 | grep -v -i warn
true
