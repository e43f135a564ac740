# One device call (<= 9 min): the grasp_multidex ablations of appendix Tables A1-A3 (evals/grasp_ablation.py) at the
# full model size, or (MODE=lambda) the trainable guidance scale of appendix F (evals/grasp_lambda_fit.py).
#
# Carry: .whl (see setup.sh) and .objbundle, the built objects in compact form (the GPU host has no meshes; all 58
# objects in 12 MB, SDF grids rebuilt on load; setup.sh exports it as $SDJAX_OBJECT_BUNDLE):
#   python -m sdjax.data.objects --export-bundle .objbundle --list all --compact
# Training itself reads the clouds from assets/grasps_small/object_pcds_nors.pkl.
# Usage (device tool): bash evals/device/grasp_ablation_h100.sh   with carry [".whl", ".objbundle"]
#   MODE=ablation (default): GRID (default all four axes: 6 training configurations, PointNet / PointNet++, cross /
#     self attention, T 30 / 100 / 500 / 1000) trained for TRAIN_S seconds each at the h100 preset size on
#     assets/grasps_small, then every sampling setting (lambda 0 / 0.1 / 0.5 / 1.0 on the base checkpoint, w/o and
#     w/ opt. elsewhere: 14) on N_OBJECTS unseen objects x PER_OBJECT rotations, physics-tested in MJX (one scene and
#     compile per piece bucket for all settings and objects). Estimate (not yet measured): ~6 x (compile + TRAIN_S) + 14 sampler
#     compiles + one MJX compile per piece bucket. If it does not fit one call, run it in two calls that merge into one JSON:
#     GRID=encoder,attention, then GRID=T,lambda MERGE=1 (put the first call's grasp_ablation.json into docs/results/
#     before the second).
#   MODE=lambda: train the base configuration for TRAIN_S seconds, fit lambda(t) for FIT_ITERS steps, evaluate the
#     learned schedule against lambda 0 / 0.1 / 0.5 / 1.0.
# Outputs (copied to $OUT): docs/results/grasp_ablation.json or grasp_lambda_fit.json, docs/img/grasp_learned_lambda.png,
# docs/results_grasp.md and the logs. Commit them from the lead's checkout after checking machine == "h100".
set -x
source evals/device/setup.sh || exit 1
[ -n "$SDJAX_OBJECT_BUNDLE" ] || { echo "carry .objbundle (see the header)"; exit 1; }
MODE=${MODE:-ablation}
TRAIN_S=${TRAIN_S:-20}  # MODE=lambda: the base model's training seconds (60 recommended)
N_OBJECTS=${N_OBJECTS:-3}
PER_OBJECT=${PER_OBJECT:-32}
GRID=${GRID:-encoder,attention,T,lambda}
MERGE_FLAG=""; [ -n "$MERGE" ] && MERGE_FLAG="--merge"
FIT_ITERS=${FIT_ITERS:-100}
FIT_OBJECTS=${FIT_OBJECTS:-"contactdb+cube_small contactdb+cylinder_small ycb+foam_brick ycb+tuna_fish_can"}
mkdir -p $OUT
if [ "$MODE" = ablation ]; then
  timeout 500 python3 evals/grasp_ablation.py --grid $GRID $MERGE_FLAG --preset h100 --steps 12000 \
    --train-time $TRAIN_S --dataset assets/grasps_small/grasps.npz --sim mjx --n-objects $N_OBJECTS \
    --per-object $PER_OBJECT 2>&1 | grep -v Warning | tee $OUT/grasp_ablation.log
  cp docs/results/grasp_ablation.json $OUT/ 2>/dev/null
else
  timeout 150 python3 -m sdjax.cli.train --exp grasp_multidex --preset h100 --data.dataset assets/grasps_small/grasps.npz \
    --out runs/grasp_lambda_base --train.time_limit_s $TRAIN_S --no-progress 2>&1 | grep -v Warning | tail -3
  timeout 380 python3 evals/grasp_lambda_fit.py --ckpt runs/grasp_lambda_base --iters $FIT_ITERS --batch 64 \
    --fit-objects $FIT_OBJECTS \
    --eval-batch 128 --sim mjx --n-objects $N_OBJECTS --per-object $PER_OBJECT 2>&1 | grep -v Warning \
    | tee $OUT/grasp_lambda_fit.log
  cp docs/results/grasp_lambda_fit.json docs/img/grasp_learned_lambda.png $OUT/ 2>/dev/null
fi
cp docs/results_grasp.md $OUT/ 2>/dev/null
true
