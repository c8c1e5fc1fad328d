#!/usr/bin/env bash
# A third learner: the pilot that picks it, then its row of the comparison.
#
#   ROOT=/work/runs/learners bash docs/results/learners/commands.sh pilot
#   ROOT=/work/runs/learners bash docs/results/learners/commands.sh row
#   bash docs/results/learners/commands.sh table
#
# The pilot (README.md, "The pilot, and the rule that picks the row's learner"):
# hammering with impedance, profile=reproduction, seeds 0-2 in one process, 150k steps
# per seed, each seed stopping at the criterion over 100 and 500 episodes; CrossQ at
# width 64 and 256 (batch 256) and TD3 at width 64. Compact records. Idempotent: the
# sweep skips seeds complete under ROOT or published here, publishes each seed that
# completes, and resumes the others from their checkpoints under ROOT.
#
# The row (fixed by the pilot's rule, README.md): CrossQ at width 64, the paper's 3 tasks
# x 4 action spaces, seeds 0-4 in one process per cell, profile=reproduction, 250k
# steps per seed (40 core-hours over 60 runs at the pilot's 8.65 ms per step and seed),
# each seed stopping at the criterion over 100 and 500 episodes.
#
# table: the row's committed cells beside PPO and SAC (analysis/learners.md, summary.md,
# learners.png), and the results page's learners block pasted from summary.md.
set -euo pipefail
ROOT=${ROOT:-runs/learners}
PUBLISH=${PUBLISH:-docs/results/learners}
PY=${PY:-python}
sweep() {
    nice -n 5 "$PY" -m torchrl_actionspaces.study.sweep --compact --jobs 1 "$@" \
        profile=reproduction stop_at_criterion=true exit_on_agent_stop=true logger.backend=csv
}
pilot() {
    sweep --root "$ROOT/pilot/$1" --publish "$PUBLISH/pilot/$1" --seeds 0-2 --tasks hammer \
        --controllers impedance --total-frames 150000 "${@:2}"
}
case "${1:-pilot}" in
    td3_64|pilot) pilot td3_64 --algorithms td3 hidden=64 ;;&
    crossq_64|pilot) pilot crossq_64 --algorithms crossq hidden=64 batch_size=256 ;;&
    crossq_256|pilot) pilot crossq_256 --algorithms crossq hidden=256 batch_size=256 ;;
    row) sweep --root "$ROOT/row" --publish "$PUBLISH/row" --seeds 0-4 --algorithms crossq \
        --tasks peg_insertion,hammer,pushing --total-frames 250000 hidden=64 batch_size=256 ;;
    table) "$PY" -m torchrl_actionspaces.analysis.learners "$PUBLISH/row" --first docs/results/study \
        --second docs/results/reproduction --out "$PUBLISH/analysis"
        "$PY" docs/results/update_page.py ;;
esac
