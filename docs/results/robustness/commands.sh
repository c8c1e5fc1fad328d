#!/usr/bin/env bash
# The robustness study: do the model-based action spaces keep their lead when the model
# is wrong? PPO on hammering and peg insertion with six action spaces (profile=released,
# 1M steps, stop at the criterion), their actors exported, every actor evaluated on the
# zero-shot grid (torchrl_actionspaces/study/zero_shot.py, GRID), and the model-based action
# spaces trained with the controller's masses x0.8 and x1.25.
#
#   ROOT=/work/runs/robustness bash docs/results/robustness/commands.sh [nominal|grid|mismatch]
#   ROOT=/work/runs/robustness bash docs/results/robustness/commands.sh [rigid_body|damping]
#
# rigid_body and damping (compensation.md, its plan and rules fixed before they ran): the
# four model-based action spaces trained with controller_settings.compensation=rigid_body
# (seeds 0-4, otherwise as nominal) and exported; their actors on the grid and the two
# damping columns (the study's observation scale), the study's actors on the two columns.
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
    rigid_body)
        sweep --root "$ROOT/rigid_body" --publish "$HERE/rigid_body" --controllers "$MODEL_BASED" \
            --seeds 0-4 controller_settings.compensation=rigid_body
        for cell in "$ROOT"/rigid_body/ppo/*/*; do
            "$PY" -m torchrl_actionspaces.tools.export "$cell" "$HERE/actors_rigid_body"
        done ;;
    damping)
        DAMPING="joint damping x0.5,joint damping x0.75"
        nice -n 5 "$PY" -m torchrl_actionspaces.study.zero_shot "$HERE/actors_rigid_body" \
            --out "$HERE/evaluations_rigid_body" --episodes 100 --perturbations "grid,$DAMPING" \
            --scale "$HERE/evaluations/observation_scale.json"
        nice -n 5 "$PY" -m torchrl_actionspaces.study.zero_shot "$HERE/actors" \
            --out "$HERE/evaluations_damping" --episodes 100 --perturbations "nominal,$DAMPING" ;;
esac
