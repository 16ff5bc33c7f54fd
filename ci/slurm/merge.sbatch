#!/bin/bash
# Merges the shards of ci/slurm/sweep.sbatch (same QUADPULLEY_SHARDS, _BASE, _STEP and OUT) and
# judges the sweep's gate: exit 0 pass, 1 fail, 2 a missing or corrupt shard (named).
# Submitted by ci/slurm/submit.sh with --dependency=afterok on the array.
#SBATCH --job-name=qp-merge
#SBATCH --cpus-per-task=1
#SBATCH --output=qp-merge-%j.log
set -euo pipefail
: "${QUADPULLEY:=quadpulley}"
: "${OUT:=out/slurm}"
n="${QUADPULLEY_SHARDS:-3}" base="${QUADPULLEY_SHARD_BASE:-0}" step="${QUADPULLEY_SHARD_STEP:-1}"
shards=()
for ((k = 0; k < n; k++)); do shards+=("$OUT/shard-$((base + k * step))"); done
exec "$QUADPULLEY" merge "${shards[@]}" --out "$OUT/merged" --summary "$OUT/summary.md"
