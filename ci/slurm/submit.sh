#!/bin/bash
# Submits the sweep as an array of QUADPULLEY_SHARDS tasks (default 3) and its merge, which
# runs once every task completed (afterok). Environment (passed on to the jobs): QUADPULLEY (the
# binary), SWEEP, OUT, QUADPULLEY_SHARDS. Prints the array's and the merge's job IDs.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
export QUADPULLEY_SHARDS="${QUADPULLEY_SHARDS:-3}" QUADPULLEY_SHARD_BASE=0 QUADPULLEY_SHARD_STEP=1
array="$(sbatch --parsable --array="0-$((QUADPULLEY_SHARDS - 1))" "$here/sweep.sbatch")"
array="${array%%;*}"
# a task that fails (cancelled, node lost) makes the dependency unsatisfiable: Slurm then
# removes the merge instead of leaving it pending for ever; after rerunning the task, submit the
# merge again (see sweep.sbatch)
merge="$(sbatch --parsable --kill-on-invalid-dep=yes --dependency="afterok:$array" "$here/merge.sbatch")"
echo "$array ${merge%%;*}"
