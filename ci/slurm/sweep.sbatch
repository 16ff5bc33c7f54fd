#!/bin/bash
# One shard of a quadpulley sweep per Slurm array task; ci/slurm/submit.sh submits it with its
# merge. Alone: `sbatch --array=0-2 ci/slurm/sweep.sbatch` (task IDs BASE + (K - 1) x STEP for
# shards K = 1..SHARDS). A failed task is rerun as it was: `sbatch --array=1 ci/slurm/sweep.sbatch`
# runs shard 2 again (the count, base and step are fixed here, not read from the array's shape),
# and a requeued task resumes its own unfinished runs. Rerun with the environment the array had
# (QUADPULLEY, SWEEP, OUT, QUADPULLEY_SHARDS exported as before), then merge once it is done:
#   r=$(sbatch --parsable --array=1 ci/slurm/sweep.sbatch)
#   sbatch --dependency=afterok:$r ci/slurm/merge.sbatch
# (submit.sh's merge is removed when a task fails: --kill-on-invalid-dep). A stepped array needs
# its step here and for the merge: QUADPULLEY_SHARD_STEP=2 sbatch --array=0-4:2 ...; a step that
# disagrees with the array's is refused.
#SBATCH --job-name=qp-sweep
#SBATCH --array=0-2
#SBATCH --cpus-per-task=1
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=qp-sweep-%A_%a.log
set -euo pipefail
: "${QUADPULLEY:=quadpulley}"
: "${SWEEP:=worlds/sweeps/paper-figures.toml}"
: "${OUT:=out/slurm}"
export QUADPULLEY_SHARDS="${QUADPULLEY_SHARDS:-3}"
export QUADPULLEY_SHARD_BASE="${QUADPULLEY_SHARD_BASE:-0}"
export QUADPULLEY_SHARD_STEP="${QUADPULLEY_SHARD_STEP:-1}"
mkdir -p "$OUT"
# exit 0 once this shard's runs completed, whatever its share of the gate: the merge judges it
exec "$QUADPULLEY" sweep "$SWEEP" --shard-from-env --out "$OUT/shard-$SLURM_ARRAY_TASK_ID"
