#!/usr/bin/env bash
# Pushing, diagnosed: the candidate fixes, each a labelled row on 2 seeds.
#
#   ROOT=/work/runs/pushing bash docs/results/pushing/commands.sh
#
# Every row is profile=released (the first study's) with one change. PPO, pushing, the
# impedance and inverse-dynamics controllers (the rows of the ablation's push_observation,
# which this completes), seeds 0 and 1 side by side in one process per cell, 1M steps,
# each seed stopping at the criterion (window 100). Idempotent like the ablation: the sweep
# skips seeds complete under ROOT or published under PUBLISH and publishes each seed that
# completes.
#
# Rows and the rule that fixed them, written before any of them ran (2026-12-20, 00:13
# UTC), from the open-loop planner of README.md ("The reward's optimum"):
# - push_weight: the block-position weight of the reward raised from 10 to 20, the
#   smallest of 10, 20, 30 whose best-found open-loop return (CEM, impedance) scores the
#   criterion or more (10: -1.086 at 0.82, while the score-1.0 push returns -1.39; 20:
#   -1.742 at 1.00).
# - push_obs_weight: push_weight with the paper's 26-number observation (the ablation's
#   push_observation row is the observation alone).
# - push_obs_ent0 (added 2026-12-20, 00:36 UTC, after push_weight's impedance seeds
#   stood at 0.65-0.71 at 0.82M and push_obs_weight's at 0.80 (seed 0, at 0.20M) and
#   0.69): the paper's observation with PPO's entropy coefficient 0 instead of 0.01. The
#   first study's PPO pushing policies grew their exploration std to 1.1-2.0 and their
#   mean action scored up to 0.18 above their samples; the criterion counts the sampled
#   training episodes.
# Rule for the reproduction profile, fixed 2026-12-20, 00:59 UTC, before push_obs_weight's
# inverse-dynamics seeds and any of push_obs_ent0 finished: a row's change joins
# profile=reproduction's pushing correction (beside the paper's observation) if its row
# reaches the criterion (window 100) on more of its 4 runs than the observation alone
# (the ablation's push_observation: 1 of 4); if two rows qualify, the one with more runs
# at the criterion (a tie: neither). Otherwise the correction is the observation alone.
set -euo pipefail
ROOT=${ROOT:-runs/pushing}
PUBLISH=${PUBLISH:-docs/results/pushing/runs}
PY=${PY:-python}
sweep() { nice -n 5 "$PY" -m torchrl_actionspaces.sweep --jobs 1 --seeds 0,1 "$@" stop_at_criterion=true logger.backend=csv; }
row() { sweep --root "$ROOT/$1" --publish "$PUBLISH/$1" --tasks pushing --algorithms ppo \
    --controllers impedance,inverse_dynamics --total-frames 1000000 profile=released "${@:2}"; }

case "${1:-all}" in
    push_weight|all) row push_weight "env_settings.reward_weights=[20.0,1.0,1.0,0.01]" ;;&
    push_obs_weight|all) row push_obs_weight paper=pushing_observation \
        "env_settings.reward_weights=[20.0,1.0,1.0,0.01]" ;;&
    push_obs_ent0|all) row push_obs_ent0 paper=pushing_observation ent_coef=0.0 ;;
esac
