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
# Rows and the rule that fixed them, written before any of them ran, from the open-loop
# planner of README.md ("The reward's optimum"):
# - push_weight: the block-position weight of the reward raised from 10 to 20, the
#   smallest of 10, 20, 30 whose best-found open-loop return (CEM, impedance) scores the
#   criterion or more (10: -1.086 at 0.82, while the score-1.0 push returns -1.39; 20:
#   -1.742 at 1.00).
# - push_obs_weight: push_weight with the paper's 26-number observation (the ablation's
#   push_observation row is the observation alone).
# - push_obs_ent0 (added after push_weight's impedance seeds
#   stood at 0.65-0.71 at 0.82M and push_obs_weight's at 0.80 (seed 0, at 0.20M) and
#   0.69): the paper's observation with PPO's entropy coefficient 0 instead of 0.01. The
#   first study's PPO pushing policies grew their exploration std to 1.1-2.0 and their
#   mean action scored up to 0.18 above their samples; the criterion counts the sampled
#   training episodes.
# Rule for the reproduction profile, fixed before push_obs_weight's
# inverse-dynamics seeds and any of push_obs_ent0 finished: a row's change joins
# profile=reproduction's pushing correction (beside the paper's observation) if its row
# reaches the criterion (window 100) on more of its 4 runs than the observation alone
# (the ablation's push_observation: 1 of 4); if two rows qualify, the one with more runs
# at the criterion (a tie: neither). Otherwise the correction is the observation alone.
#
# push_7710098 and its rule, written before it ran: profile=released with the pushing
# state of gym-kuka-mujoco at 7710098, where examples/run_PPO_pushing.sh launches joint
# PD, impedance and torque (the line of work before 785c1fa's observation overwrite),
# each setting read in that commit's files (README.md, "The released state the PPO runs
# had"):
# - env_settings.observation=state: 27 numbers, 10 x [qpos, qvel] of the whole world
#   (arm and block);
# - env_settings.reward_weights (1, 0.1, 1, 0.01): block position 1, rotation 0.1
#   (5062165);
# - env_settings.scene_friction 0.3: the table and the block (3c823eb);
# - controller_settings.model_tool_mass_kg=0.1582: the controllers' own model
#   (full_pushing_experiment_no_collision.xml) gave the peg its geoms' mass, 0.1582 kg
#   27.4 mm along the tool axis, so 8.3 N of the simulated 1 kg tool go uncompensated;
# - ent_coef=0.01: the released PPO files' value, part of that state (push_obs_ent0's
#   0 is this project's correction, not the released state).
# Rule: if push_7710098 reaches the criterion (window 100) on more of its 4 runs than
# push_obs_ent0 did (2 of 4: both impedance seeds, neither inverse-dynamics seed), a
# 5-seed row of all four PPO pushing cells (torque, joint PD, inverse dynamics,
# impedance) with these settings follows; single-factor rows (one of the four settings
# each) only if the combined row answers. Otherwise neither.
set -euo pipefail
ROOT=${ROOT:-runs/pushing}
PUBLISH=${PUBLISH:-docs/results/pushing/runs}
PY=${PY:-python}
sweep() { nice -n 5 "$PY" -m torchrl_actionspaces.study.sweep --jobs 1 --seeds 0,1 "$@" stop_at_criterion=true logger.backend=csv; }
row() { sweep --root "$ROOT/$1" --publish "$PUBLISH/$1" --tasks pushing --algorithms ppo \
    --controllers impedance,inverse_dynamics --total-frames 1000000 profile=released "${@:2}"; }

case "${1:-all}" in
    push_weight|all) row push_weight "env_settings.reward_weights=[20.0,1.0,1.0,0.01]" ;;&
    push_obs_weight|all) row push_obs_weight paper=pushing_observation \
        "env_settings.reward_weights=[20.0,1.0,1.0,0.01]" ;;&
    push_obs_ent0|all) row push_obs_ent0 paper=pushing_observation ent_coef=0.0 ;;&
    push_7710098|all) row push_7710098 env_settings.observation=state \
        "env_settings.reward_weights=[1.0,0.1,1.0,0.01]" env_settings.scene_friction=0.3 \
        controller_settings.model_tool_mass_kg=0.1582 ent_coef=0.01 ;;
esac
