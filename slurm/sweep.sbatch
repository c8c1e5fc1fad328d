#!/bin/bash
# One recipe run per array task, from a file of run commands (one per line), e.g.
#
#   python -m torchrl_actionspaces.sweep --root runs/study --write-commands runs/study/commands.txt
#   sbatch --array=1-$(wc -l < runs/study/commands.txt)%100 slurm/sweep.sbatch runs/study/commands.txt
#
# Array task k runs line k. A run already complete is skipped; one with a checkpoint
# continues with resume=true. Its output goes to run.log in its run directory.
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
run_dir=$(grep -o 'output_dir=[^ ]*' <<<"$line" | cut -d= -f2-)
frames=$(grep -o 'total_frames=[0-9]*' <<<"$line" | cut -d= -f2-)

if "$python" - "$run_dir/summary.json" "$frames" <<'EOF'
import json, sys
try:
    summary = json.load(open(sys.argv[1]))
except OSError:
    sys.exit(1)
sys.exit(0 if summary["complete"] and summary["total_frames"] >= int(sys.argv[2]) else 1)
EOF
then
    echo "complete, skipped: $run_dir"
    exit 0
fi
resume=false
compgen -G "$run_dir/checkpoints/ckpt_*.pt" >/dev/null && resume=true
mkdir -p "$run_dir"

timeout_soon() {
    kill -TERM "$pid"
    wait "$pid"
    scontrol requeue "${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}"
    exit 0
}
preempted() {
    wait "$pid"  # the run got the same SIGTERM and is writing its checkpoint
    exit 143
}
trap timeout_soon USR1
trap preempted TERM

echo "# $(date '+%Y-%m-%d %H:%M:%S') slurm ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}: $line resume=$resume" >>"$run_dir/run.log"
eval "exec $line resume=$resume" >>"$run_dir/run.log" 2>&1 &
pid=$!
wait "$pid"
