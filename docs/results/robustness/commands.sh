#!/usr/bin/env bash
# The robustness study: do the model-based action spaces keep their lead when the model
# is wrong? PPO on hammering and peg insertion with six action spaces (profile=released,
# 1M steps, stop at the criterion), their actors exported, every actor evaluated on the
# zero-shot grid (torchrl_actionspaces/study/zero_shot.py, GRID), and the model-based action
# spaces trained with the controller's masses x0.8 and x1.25.
#
#   ROOT=/work/runs/robustness bash docs/results/robustness/commands.sh [nominal|grid|mismatch]
#
# Idempotent, as the other studies' commands: the sweep skips seeds complete under ROOT
# or published here and resumes the others from their checkpoints under ROOT.
set -euo pipefail
ROOT=${ROOT:-runs/robustness}
HERE=${HERE:-docs/results/robustness}
PY=${PY:-python}
TASKS=hammer,peg_insertion
ALL=impedance,inverse_dynamics,joint_pd,torque,osc,variable_impedance
MODEL_BASED=impedance,inverse_dynamics,osc,variable_impedance
sweep() {
    nice -n 5 "$PY" -m torchrl_actionspaces.study.sweep --study --compact --jobs 1 \
        --algorithms ppo --tasks "$TASKS" --total-frames ppo=1000000 "$@" \
        profile=released logger.backend=csv
}
case "${1:-all}" in
    nominal|all)
        sweep --root "$ROOT/nominal" --publish "$HERE/nominal" --controllers "$ALL" --seeds 0-4
        for cell in "$ROOT"/nominal/ppo/*/*; do  # each seed's final actor, a few tens of KB
            "$PY" -m torchrl_actionspaces.tools.export "$cell" "$HERE/actors"
        done ;;&
    grid|all)
        nice -n 5 "$PY" -m torchrl_actionspaces.study.zero_shot "$HERE/actors" \
            --out "$HERE/evaluations" --episodes 100 ;;&
    mismatch|all)
        for scale in 0.8 1.25; do
            sweep --root "$ROOT/mass_$scale" --publish "$HERE/mass_$scale" \
                --controllers "$MODEL_BASED" --seeds 0-2 controller_settings.mass_scale=$scale
        done ;;
esac
