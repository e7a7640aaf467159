#!/bin/bash
# A Monte-Carlo study as a Slurm job array: task I of N runs `sim ... --shard I/N` into its
# own folder; a last job (run after the array, see below) merges the N folders into exactly
# what one machine would have written.
#
#   sbatch docs/slurm-sweep.sbatch                         # the array (edit STUDY first)
#   sbatch --dependency=afterok:<array job id> --wrap \
#     "./target/release/sim merge runs/study/shard-* --out runs/study/merged"
#
# A task that is preempted or times out can simply be resubmitted: --resume continues its
# folder (it runs only the missing runs and gives the same result).
#SBATCH --job-name=na-sweep
#SBATCH --array=0-9
#SBATCH --cpus-per-task=2
#SBATCH --mem=200M
#SBATCH --time=01:00:00
#SBATCH --output=runs/study/slurm-%A_%a.log

set -euo pipefail
N=${SLURM_ARRAY_TASK_COUNT:-10}
I=${SLURM_ARRAY_TASK_ID}
STUDY=(configs/paper.toml --seeds 0-99999 --set "plant.model_changes[0].period_scale=1.5,2")

mkdir -p runs/study
exec ./target/release/sim "${STUDY[@]}" --shard "$I/$N" --resume --out "runs/study/shard-$I"
