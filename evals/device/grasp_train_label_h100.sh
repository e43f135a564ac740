# One device call (issue 4): train grasp_multidex for TRAIN_S seconds (the H100 recipe of docs/results_grasp.md:
# preset cpu, grasps within 10 mm), send the checkpoint home in parts, then label model samples on the SEEN objects
# for the grasp scorer (evals/grasp_scorer.py --evaluated): PER_OBJECT grasps per seen object, each the scorer's best
# of RERANK_K refined draws by SCORER (default the squeeze-target scorer), with and without guidance, physics-tested in C MuJoCo on the host's cores. The labels of
# grasps the current scorer ranks high are the ones that teach it where it is wrong.
# Carry [".whl", ".objbundle"]. Writes into $OUT: grasp_metrics.jsonl, ckpt.tgz.part_* (tar of
# runs/grasp_h100/checkpoints/<step>, `cat ckpt.tgz.part_* | tar xzf -` at home), samples_seen_label.npz and its
# eval record grasp_h100_seen_label.json. LABEL_S bounds the labelling eval (its record is written at the end only).
# MAX_PEN (mm, default 10; 0 = no filter) and PEN_RULE (default nearest_point, the recipe's rule until 2026-12-24):
# sdjax-train --data.max_penetration_mm / --data.penetration_rule. PEN_RULE=sdf needs every seen object's SDF grid,
# which a compact bundle rebuilds on load (1-3 s an object) before training starts; by the SDF only 10 of the
# shipped 4,690 grasps lie deeper than 10 mm, so MAX_PEN=0 trains on nearly the same grasps without that cost.
# On 2026-12-24 (H200) MAX_PEN=0 TRAIN_S=420 LABEL_S=0 trained from scratch to step 57,549; with the headline
# evaluation it reached 58.4 / 55.6 % (docs/data.md, "Training on all 4,690").
set -x
source evals/device/setup.sh || exit 1
TRAIN_S=${TRAIN_S:-270}; PER_OBJECT=${PER_OBJECT:-16}; RERANK_K=${RERANK_K:-4}; LABEL_S=${LABEL_S:-200}
SEED=${SEED:-2}; CKPT=${CKPT:-runs/grasp_h100}; SCORER=${SCORER:-assets/grasp_scorer_squeeze.npz}
MAX_PEN=${MAX_PEN:-10}; PEN_RULE=${PEN_RULE:-nearest_point}
[ "$TRAIN_S" -gt 0 ] && python3 -m sdjax.cli.train --exp grasp_multidex --preset cpu \
  --data.dataset runs/data/multidex_like/grasps.npz --out $CKPT --train.time_limit_s $TRAIN_S --train.steps 200000 \
  --train.log_every 200 --no-progress --resume --data.max_penetration_mm $MAX_PEN --data.penetration_rule $PEN_RULE 2>&1 | grep --line-buffered -v -i warn
cp $CKPT/metrics.jsonl $OUT/grasp_metrics.jsonl
S=$(ls $CKPT/checkpoints | sort -n | tail -1)
tar czf - -C . $CKPT/checkpoints/$S | split -b 15m - $OUT/ckpt.tgz.part_
no_sweep() { timeout $LABEL_S python3 -m sdjax.cli.eval --exp grasp_multidex --ckpt $CKPT --sim mujoco --workers 16 \
  --protocol scenediffuser --guidance-sweep "" "$@" 2>&1 | grep --line-buffered -v -i warn; }
[ "$LABEL_S" -gt 0 ] && no_sweep --objects seen --per-object $PER_OBJECT --refine-steps 60 \
  --rerank-scorer $SCORER --rerank-k $RERANK_K --seed $SEED \
  --save-grasps $OUT/samples_seen_label.npz --out $OUT/grasp_h100_seen_label.json
ls -la $OUT
true
