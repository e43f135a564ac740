# One device call that finishes what it can of the grasp chain (issues 10 and 4) on a warm machine: continue the
# default dataset for SYNTH_S seconds (evals/device/synth_h100.sh), then train grasp_multidex for TRAIN_S seconds
# on whatever dataset that assembled and evaluate it within EVAL_S seconds (evals/device/grasp_multidex_h100.sh;
# EVAL_S=0 trains only: evaluate in the next call with `TRAIN_S=0 bash evals/device/grasp_multidex_h100.sh`, as an
# evaluation with its compiles takes most of a call). Carry as for synth_h100.sh, plus
# "runs/data/multidex_like/parts" to continue the shards of an earlier call. On a machine kept warm since the last
# call, runs/ (shards, XLA cache, checkpoint) is still there.
# Returns in $OUT the files of both scripts (8 files).
SYNTH_S=${SYNTH_S:-200} bash evals/device/synth_h100.sh
TRAIN_S=${TRAIN_S:-180} bash evals/device/grasp_multidex_h100.sh
