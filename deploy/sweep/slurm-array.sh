#!/bin/bash
# A turret sweep campaign as a Slurm array job: task I of N runs slice I of the same campaign; when every
# task is done, `turret sweep merge` joins the slices into exactly what one `turret sweep` would write.
#   sbatch --array=0-15 deploy/sweep/slurm-array.sh            # 16 shards
#   turret sweep merge campaign/shard-* --out campaign/all     # afterwards (or an afterok dependency job)
#SBATCH --job-name=turret-sweep
#SBATCH --cpus-per-task=4
#SBATCH --time=00:30:00
set -euo pipefail
N=${SLURM_ARRAY_TASK_COUNT:?run with sbatch --array=0-(N-1)}
I=${SLURM_ARRAY_TASK_ID:?}
exec turret sweep --count "${COUNT:-10000}" --seed "${SEED:-1}" --jobs "${SLURM_CPUS_PER_TASK:-1}" \
    --shard "$I/$N" --no-plots --out "campaign/shard-$I"
