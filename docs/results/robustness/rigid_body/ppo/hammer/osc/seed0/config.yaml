algorithm: ppo
task: hammer
controller: osc
seed: 0
seeds:
- 0
- 3
profile: released
released: ''
paper: ''
total_frames: 1000000
output_dir: /work/runs/robustness/rigid_body/ppo/hammer/osc
resume: true
overwrite: true
num_envs: 8
frames_per_batch: 2048
lr: 0.001
gamma: 1.0
gae_lambda: 0.95
vf_coef: 0.5
ent_coef: 0.01
max_grad_norm: 0.5
num_minibatches: 4
epochs: 4
clip_epsilon: 0.2
hidden: 64
timeout_terminal: true
obs_norm: false
controller_settings:
  compensation: rigid_body
env_settings:
  torque_limit_nm: 300.0
  robot_friction: 0.6
  tool_friction: 0.6
  scene_friction: 0.6
  episode_substeps: 310
  observation: state
  nail_observation_scale: 10.0
  nail_friction_solimp:
  - 1.0
  - 0.9
  - 0.001
  nail_limit_solimp:
  - 0.9
  - 0.95
  - 0.001
window: 100
criterion: 0.8
also_windows: []
stop_at_criterion: true
exit_on_agent_stop: true
checkpoint_interval: 50000
num_collectors: 0
torch_threads: 1
portable: false
video_interval: 0
progress: false
logger:
  backend: csv
  project: torchrl-actionspaces
