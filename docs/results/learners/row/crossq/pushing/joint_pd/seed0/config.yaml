algorithm: crossq
task: pushing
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
total_frames: 250000
output_dir: /work/runs/learners/row/crossq/pushing/joint_pd
resume: false
overwrite: true
num_envs: 1
frames_per_batch: 1
utd_ratio: 1
learning_starts: 5000
buffer_size: 50000
batch_size: 256
lr: 0.001
gamma: 0.99
alpha_init: 1.0
policy_delay: 3
hidden: 64
critic_hidden: null
renorm_momentum: 0.01
renorm_warmup: 100000
reward_scale: 10.0
timeout_terminal: true
obs_norm: false
controller_settings:
  kd_from: unscaled
env_settings:
  torque_limit_nm: 300.0
  robot_friction: 0.6
  tool_friction: 0.3
  observation: full
  orientation_penalty: rotation
  block_solimp:
  - 1.0
  - 0.9
  - 0.001
window: 100
criterion: 0.8
also_windows:
- 500
stop_at_criterion: true
exit_on_agent_stop: true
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
