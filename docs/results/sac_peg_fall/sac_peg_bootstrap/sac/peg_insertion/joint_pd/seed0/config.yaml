algorithm: sac
task: peg_insertion
controller: joint_pd
seed: 0
seeds:
- 0
- 1
- 2
- 3
- 4
profile: reproduction
released: ''
paper: ''
total_frames: 2000000
output_dir: /work/runs/sac_peg_fall/sac_peg_bootstrap/sac/peg_insertion/joint_pd
resume: true
overwrite: true
num_envs: 1
frames_per_batch: 1
utd_ratio: 1
learning_starts: 100
buffer_size: 50000
batch_size: 64
lr: 0.0003
gamma: 0.99
tau: 0.005
alpha_init: 1.0
hidden: 64
reward_scale: null
timeout_terminal: false
obs_norm: false
controller_settings:
  kd_from: unscaled
env_settings:
  torque_limit_nm: 300.0
  robot_friction: 0.2
  tool_friction: 0.3
  scene_friction: 0.2
  hole_clearance_m: 0.00714
  observation_frame: peg_tip
  hole_rotation: random_axis
window: 100
criterion: 0.8
also_windows:
- 500
stop_at_criterion: false
exit_on_agent_stop: false
checkpoint_interval: 25000
num_collectors: 0
torch_threads: 1
compile: true
portable: false
log_interval: 1000
video_interval: 0
progress: false
logger:
  backend: csv
  project: torchrl-actionspaces
