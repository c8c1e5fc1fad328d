#!/bin/bash
# One cell's recipe process per array task, from a file of run commands (one per line:
# a cell's pending seeds, trained side by side), e.g.
#
#   python -m torchrl_actionspaces.study.sweep --study --root runs/study \
#       --write-commands runs/study/commands.txt
#   sbatch --array=1-$(wc -l < runs/study/commands.txt)%100 slurm/sweep.sbatch runs/study/commands.txt
#
# Array task k runs line k as the sweep would. Its seeds live in output_dir/seed<j>:
# those already complete are skipped, the others go on together (resume=true when they
# have checkpoints), and when the process exits to regroup (exit_on_agent_stop: a seed
# stopped at the criterion) the seeds it left go on at once. Output is appended to the
# cell's run_seeds<...>.log, as the sweep's.
# Timeout: 120 s before the limit this shell gets USR1, stops the run (SIGTERM: it writes
# a checkpoint and exits) and requeues the task, which then resumes. Preemption: Slurm
# sends SIGTERM to the run as well (it checkpoints) and, with --requeue, runs the task again.
#
#SBATCH --job-name=actionspaces
#SBATCH --cpus-per-task=1
#SBATCH --mem=4G
#SBATCH --time=06:00:00
#SBATCH --output=slurm-%A_%a.out
#SBATCH --requeue
#SBATCH --signal=B:USR1@120
set -uo pipefail

commands=${1:?usage: sbatch --array=1-N slurm/sweep.sbatch COMMANDS_FILE}
line=$(sed -n "${SLURM_ARRAY_TASK_ID}p" "$commands")
[ -n "$line" ] || { echo "no command on line ${SLURM_ARRAY_TASK_ID} of $commands"; exit 1; }
python=${line%% *}
cell_dir=$(grep -o 'output_dir=[^ ]*' <<<"$line" | cut -d= -f2-)
frames=$(grep -o 'total_frames=[0-9]*' <<<"$line" | cut -d= -f2-)
seeds=$(grep -o 'seeds=[^ ]*' <<<"$line" | cut -d= -f2-)

# The next seeds to train together and whether they resume ("1,3 true"), or nothing
# when every seed is complete: the sweep's rule (study.plan.seed_state), one group at a time.
next_group() {
    "$python" - "$cell_dir" "$frames" "$seeds" <<'EOF'
import sys
from pathlib import Path

from torchrl_actionspaces.training.config import parse_seeds
from torchrl_actionspaces.study.plan import checkpoint_frames, seed_state

cell, frames = Path(sys.argv[1]), int(sys.argv[2])
groups = {}
for seed in parse_seeds(sys.argv[3]):
    state = seed_state(cell / f"seed{seed}", frames)
    if state == "resume":
        groups.setdefault(checkpoint_frames(cell / f"seed{seed}"), []).append(seed)
    elif state == "fresh":
        groups.setdefault("fresh", []).append(seed)
for key, group in groups.items():
    print(",".join(map(str, group)), "false" if key == "fresh" else "true")
    break
EOF
}

pid=""
timeout_soon() {
    if [ -n "$pid" ]; then
        kill -TERM "$pid"
        wait "$pid"
    fi
    scontrol requeue "${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}"
    exit 0
}
preempted() {
    [ -z "$pid" ] || wait "$pid"  # the run got the same SIGTERM and is writing its checkpoint
    exit 143
}
trap timeout_soon USR1
trap preempted TERM

previous=""
while group=$(next_group) && [ -n "$group" ]; do
    read -r run_seeds resume <<<"$group"
    log="$cell_dir/run_seeds${run_seeds//,/_}.log"
    if [ "$run_seeds" = "$previous" ]; then  # it exited 0 and left them as they were
        echo "seeds $run_seeds of $cell_dir did not complete, see $log"
        exit 1
    fi
    previous=$run_seeds
    mkdir -p "$cell_dir"
    start="resume=true"  # a fresh group starts afresh, replacing what its seeds hold
    [ "$resume" = true ] || start="overwrite=true resume=false"
    command="$(sed "s/ seeds=[^ ]*/ seeds=$run_seeds/" <<<"$line") $start"
    echo "# $(date '+%Y-%m-%d %H:%M:%S') slurm ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}:" \
        "$command" >>"$log"
    eval "exec $command" >>"$log" 2>&1 &
    pid=$!
    wait "$pid"
    status=$?
    pid=""
    [ "$status" -eq 0 ] || exit "$status"
done
[ -n "$previous" ] || echo "complete, skipped: $cell_dir (seeds $seeds)"
