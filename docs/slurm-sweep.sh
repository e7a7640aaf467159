#!/usr/bin/env bash
# A Monte-Carlo study on Slurm: N shard tasks as one job array, then a merge job chained on
# exactly those tasks. Run it again at any time (after a failed, cancelled or timed-out task,
# say): it leaves finished shards alone, waits for shards still queued or running, submits only
# the rest, and chains a new merge on them. See docs/shards.md.
#
#   docs/slurm-sweep.sh [OPTIONS] STUDY_DIR N -- SIM_ARGS...
#   docs/slurm-sweep.sh runs/study 10 -- configs/paper.toml --seeds 0-99999
#
# SIM_ARGS is the study as `sim` takes it (config, --seeds, --set, --keep); this script adds
# --shard, --resume, --threads and --out. STUDY_DIR gets shard-0 ... shard-<N-1>, merged (the
# result), logs/ (one log per task and per merge) and slurm/ (the study and the job ids).
#
# The merge job starts once every task it waits for has ended, however it ended; it merges
# when all N shards are finished, else it fails saying which are not (resubmit then).
#
# Options (each also for a rerun; the defaults suit configs/paper.toml):
#   --cpus C          CPUs per shard task; sim runs C threads (default 2)
#   --mem M           memory per shard task (default 500M)
#   --time T          time limit per shard task (default 02:00:00)
#   --merge-mem M     memory of the merge job (default 1G)
#   --merge-time T    time limit of the merge job (default 01:00:00)
#   --sbatch OPTION   passed to every sbatch, e.g. --sbatch --partition=short (repeatable)
#   --sim PATH        the sim program (default target/release/sim)
set -euo pipefail

die() {
  echo "slurm-sweep: $*" >&2
  exit 2
}

# --- In a job: a shard task, or the merge. ---------------------------------------------------
if [ "${1:-}" = "--shard-task" ]; then
  # --shard-task STUDY_DIR N THREADS SIM -- SIM_ARGS...
  study=$2 count=$3 threads=$4 sim=$5
  shift 6
  index=${SLURM_ARRAY_TASK_ID:?not in a Slurm array task}
  exec "$sim" "$@" --shard "$index/$count" --resume --threads "$threads" --out "$study/shard-$index"
fi
if [ "${1:-}" = "--merge-task" ]; then
  # --merge-task STUDY_DIR N THREADS SIM
  study=$2 count=$3 threads=$4 sim=$5
  shards=() unfinished=()
  for ((i = 0; i < count; i++)); do
    shards+=("$study/shard-$i")
    [ -e "$study/shard-$i/sweep.png" ] || unfinished+=("$i")
  done
  if [ ${#unfinished[@]} -gt 0 ]; then
    echo "slurm-sweep: not merged: shards ${unfinished[*]} of $count did not finish (their logs:" \
      "$study/logs/shard-<I>-job*.log); submit again with the same command:" >&2
    cat "$study/slurm/submit" >&2
    exit 1
  fi
  exec "$sim" merge "${shards[@]}" --threads "$threads" --out "$study/merged"
fi

# --- The submission. ---------------------------------------------------------------------------
submission=("$@")
cpus=2 mem=500M time=02:00:00 merge_mem=1G merge_time=01:00:00 sim=target/release/sim
extra=()
while [ $# -gt 0 ]; do
  case $1 in
    --cpus) cpus=${2:?--cpus needs a value}; shift 2 ;;
    --mem) mem=${2:?--mem needs a value}; shift 2 ;;
    --time) time=${2:?--time needs a value}; shift 2 ;;
    --merge-mem) merge_mem=${2:?--merge-mem needs a value}; shift 2 ;;
    --merge-time) merge_time=${2:?--merge-time needs a value}; shift 2 ;;
    --sbatch) extra+=("${2:?--sbatch needs a value}"); shift 2 ;;
    --sim) sim=${2:?--sim needs a value}; shift 2 ;;
    -h | --help) sed -n '2,24p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) break ;;
  esac
done
if [ $# -lt 3 ] || [ "$3" != "--" ]; then
  die "usage: $0 [OPTIONS] STUDY_DIR N -- SIM_ARGS... (see --help)"
fi
study=$1 count=$2
shift 3
[ $# -gt 0 ] || die "no study after --: give sim's arguments, e.g. configs/paper.toml --seeds 0-99"
[[ $count =~ ^[1-9][0-9]*$ ]] || die "N = '$count': not a positive number of shards"
[[ $cpus =~ ^[1-9][0-9]*$ ]] || die "--cpus '$cpus': not a positive number of CPUs"
for arg in "$@"; do
  case $arg in
    --shard | --shard=* | --out | --out=* | --resume | --threads | --threads=*)
      die "$arg is the script's to give: leave it out of the study" ;;
  esac
done
[ -x "$sim" ] || die "$sim: not found or not executable (cargo build --release, or --sim PATH)"
sim=$(realpath "$sim")
mkdir -p "$study/logs" "$study/slurm"
study=$(realpath "$study")

# The study is fixed by its first submission: a rerun must ask for the same one.
record="$study/slurm/study"
asked=$(printf 'directory %q\nshards %s\nsim %q\nstudy' "$PWD" "$count" "$sim"; printf ' %q' "$@"; echo)
if [ -e "$record" ]; then
  [ "$(cat "$record")" = "$asked" ] ||
    die "$study holds another study: it has
$(cat "$record")
and this submission is
$asked"
else
  printf '%s\n' "$asked" >"$record"
fi

{
  printf 'cd %q && %q' "$PWD" "$(realpath "$0")"
  printf ' %q' "${submission[@]}"
  echo
} >"$study/slurm/submit"

# What each shard needs: nothing (finished: it has sweep.png), to be waited for (its last job
# is still queued or running), or a task.
waiting=() submit=() finished=0
for ((i = 0; i < count; i++)); do
  if [ -e "$study/shard-$i/sweep.png" ]; then
    finished=$((finished + 1))
    continue
  fi
  job_file="$study/slurm/shard-$i.job"
  if [ -s "$job_file" ]; then
    job=$(cat "$job_file")
    state=$(squeue --noheader --jobs "$job" --format %T 2>/dev/null || true)
    if [ -n "$state" ]; then
      waiting+=("$job")
      continue
    fi
  fi
  submit+=("$i")
done

if [ "$finished" -eq "$count" ] && [ -e "$study/merged/sweep.png" ]; then
  echo "study $study: all $count shards finished and merged into $study/merged: nothing to do"
  exit 0
fi

dependencies=("${waiting[@]}")
if [ ${#submit[@]} -gt 0 ]; then
  list=$(IFS=,; echo "${submit[*]}")
  array=$(sbatch --parsable --job-name="sweep-$(basename "$study")" --array="$list" \
    --cpus-per-task="$cpus" --mem="$mem" --time="$time" --chdir="$PWD" \
    --output="$study/logs/shard-%a-job%A.log" "${extra[@]}" \
    "$0" --shard-task "$study" "$count" "$cpus" "$sim" -- "$@")
  array=${array%%;*}
  for i in "${submit[@]}"; do
    echo "${array}_$i" >"$study/slurm/shard-$i.job"
    dependencies+=("${array}_$i")
  done
fi

# A merge chained on an earlier submission waits for other jobs than these: it goes.
if [ -s "$study/slurm/merge.job" ]; then
  scancel "$(cat "$study/slurm/merge.job")" 2>/dev/null || true
fi
# afterany, not afterok: a failed task makes afterok unsatisfiable for good (the merge would
# wait forever), and a pending array task cancelled by scancel leaves no job record, which a
# dependency counts as satisfied. So the merge waits for the tasks to end and checks the shards.
after=()
if [ ${#dependencies[@]} -gt 0 ]; then
  after=(--dependency="afterany:$(IFS=:; echo "${dependencies[*]}")")
fi
merge=$(sbatch --parsable --job-name="merge-$(basename "$study")" "${after[@]}" \
  --cpus-per-task="$cpus" --mem="$merge_mem" --time="$merge_time" --chdir="$PWD" \
  --output="$study/logs/merge-job%j.log" "${extra[@]}" \
  "$0" --merge-task "$study" "$count" "$cpus" "$sim")
merge=${merge%%;*}
echo "$merge" >"$study/slurm/merge.job"

echo "study $study: $count shards, $finished finished, ${#waiting[@]} queued or running" \
  "(${waiting[*]:-none}), ${#submit[@]} submitted (${submit[*]:-none}${array:+ as array $array})"
echo "merge: job $merge, into $study/merged$( [ ${#dependencies[@]} -gt 0 ] && echo ", after ${dependencies[*]}")"
echo "logs: $study/logs; after a failure, run this command again"
