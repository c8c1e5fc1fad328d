#!/usr/bin/env bash
# The ablation: hammering (and peg insertion with impedance), starting from
# profile=paper and switching one difference at a time to its released value, then all of
# profile=released. Two seeds per setting, trained side by side in one process per cell;
# each seed stops once it reaches the criterion (stop_at_criterion=true).
#
#   ROOT=/work/runs/ablation bash docs/results/ablation/commands.sh
#
# Idempotent: the sweep skips the seeds complete under ROOT or published under PUBLISH
# (docs/results/ablation/runs, one directory per row), and publishes each seed that
# completes, so it resumes after an interruption, even on a machine without ROOT.
# Settings were fixed before any run, ranked by what the code reading suggests.
set -euo pipefail
ROOT=${ROOT:-runs/ablation}
PUBLISH=${PUBLISH:-docs/results/ablation/runs}
PY=${PY:-python}
sweep() { nice -n 5 "$PY" -m torchrl_actionspaces.study.sweep --jobs 1 --seeds 0,1 "$@" stop_at_criterion=true logger.backend=csv; }
row() { sweep --root "$ROOT/$1" --publish "$PUBLISH/$1" "${@:2}"; }

# PPO, hammering, 1M steps: the four controllers
ppo() { row "$1" --tasks hammer --algorithms ppo --total-frames 1000000 "${@:2}"; }
# SAC, hammering, 150k steps: impedance, joint PD, torque
sac() { row "$1" --tasks hammer --algorithms sac --total-frames 150000 \
    --controllers impedance,joint_pd,torque "${@:2}"; }
# PPO, peg insertion with impedance, 1M steps: the clearance and the learning rate
peg() { row "$1" --tasks peg_insertion --algorithms ppo --controllers impedance \
    --total-frames 1000000 "${@:2}"; }
# PPO, pushing with impedance and inverse dynamics, 1M steps
push() { row "$1" --tasks pushing --algorithms ppo \
    --controllers impedance,inverse_dynamics --total-frames 1000000 "${@:2}"; }

# in order of what the code reading suggests matters most
# The rows "released" (PPO hammering, SAC hammering, PPO peg insertion with impedance)
# are the study's profile=released runs, seeds 0 and 1 (docs/results/study, trained five
# seeds per process; SAC read at 150k: ablation --horizon), not run again here.
ppo paper                                              # the paper profile
ppo ppo_lr released=ppo_lr                             # learning rate 1e-3
sac sac_paper
# Added after the study's PPO pushing cells (profile=released)
# stayed at a rolling 0.6-0.8 through 1M steps: the released pushing observation is
# the tip velocity alone (no positions); this row is released with the paper's.
push push_observation profile=released paper=pushing_observation
peg peg_paper
peg peg_clearance_lr released=peg_clearance,ppo_lr
peg peg_clearance released=peg_clearance
peg peg_lr released=ppo_lr
ppo pd_damping --controllers joint_pd released=pd_damping                   # Kd unscaled
ppo inverse_dynamics_form --controllers inverse_dynamics released=inverse_dynamics_form
ppo released_but_lr profile=released paper=ppo_lr      # everything released but the rate
ppo hammer_observation released=hammer_observation,nail_observation_scale  # 16 numbers
sac sac_hammer_observation released=hammer_observation,nail_observation_scale
# Added before it ran, and started then beside this script: SAC
# joint PD's Box (0.2 of each joint's half range, both profiles) moves an untrained
# agent's tool 17 mm per step, against 72-111 mm with the other controllers (README,
# "Why", item 3). This row is profile=released with the Box at the full half range: the
# smallest of 0.2, 0.4, 0.6 and 1.0 half ranges (17, 34, 53, 86 mm) whose untrained tool
# step is at least torque's (76 mm), chosen before training.
sac sac_jpd_box --controllers joint_pd profile=released \
    "controller_settings.bound=[2.96706,2.0944,2.96706,2.0944,2.96706,2.0944,3.05433]"
