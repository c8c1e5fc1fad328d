#!/usr/bin/env bash
# The second study: profile=reproduction on every cell whose settings differ from the
# first study's profile=released (torchrl_actionspaces/training/profiles.py, CORRECTIONS):
# the 8 pushing cells (the paper's observation, and the pushing rows of the diagnosis),
# SAC hammering with joint PD (its bound), SAC peg insertion with inverse dynamics and
# torque (their bounds) and with joint PD (its budget). Five seeds per cell in one
# process, PPO 1M and SAC 1M environment steps per seed (SAC peg insertion with joint PD
# and torque 2M, as the authors' SAC peg files; SAC runs the compiled update), each seed
# stopping once the criterion is reached over both 100 and 500 episodes (window_500).
# Compact records.
#
#   ROOT=/work/runs/reproduction bash docs/results/reproduction/commands.sh [ppo|sac]
#
# Idempotent: the sweep skips seeds complete under ROOT or published here, publishes
# each seed that completes, and resumes the others from their checkpoints under ROOT.
# The settings of a cell are those of profiles.py at the commit its first seed records
# (summary.json "code"); they were fixed before any 5-seed run of the cell.
set -euo pipefail
ROOT=${ROOT:-runs/reproduction}
PUBLISH=${PUBLISH:-docs/results/reproduction}
PY=${PY:-python}
sweep() {
    nice -n 5 "$PY" -m torchrl_actionspaces.study.sweep --study --root "$ROOT" --publish "$PUBLISH" \
        --compact --jobs 1 --seeds 0-4 "$@" profile=reproduction logger.backend=csv
}
case "${1:-all}" in
    ppo|all) sweep --algorithms ppo --tasks pushing --total-frames ppo=1000000 ;;&
    sac|all)
        sweep --algorithms sac --tasks pushing --total-frames sac=1000000
        sweep --algorithms sac --tasks hammer --controllers joint_pd --total-frames sac=1000000
        sweep --algorithms sac --tasks peg_insertion --controllers inverse_dynamics \
            --total-frames sac=1000000
        sweep --algorithms sac --tasks peg_insertion --controllers joint_pd,torque \
            --total-frames sac=2000000 ;;
esac
