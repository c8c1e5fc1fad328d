# PPO (paper Table II; stable-baselines PPO2 where the paper is silent).
# Override any key on the command line: python recipes/ppo.py task=hammer lr=1e-3
task: hammer               # peg_insertion | hammer | pushing
controller: impedance      # torque | joint_pd | inverse_dynamics | impedance | osc | variable_impedance
seed: 0                    # one agent; seeds overrides it
seeds: null                # e.g. 0-4 or 0,3,7: one agent per seed in this process
profile: paper             # paper | released | reproduction (torchrl_actionspaces/training/profiles.py)
released: ""               # differences switched to their released value, e.g. ppo_lr,hammer_episode
paper: ""                  # differences switched to their paper value
total_frames: 1000000      # environment (policy) steps per agent, summed over its envs
output_dir: null           # seed<k>/ inside for each seed; null: the cell's own,
                           # runs/<algorithm>_<task>_<controller>_<profile>
resume: false              # continue from the latest checkpoint in output_dir
overwrite: false           # replace the run in output_dir (without it, or resume,
                           # a seed directory that holds a run is refused)

num_envs: 8                # envs per agent, all batched in one env (released: 8)
frames_per_batch: 2048     # environment steps per agent per update (8 envs x 256 steps)
lr: 2.5e-4                 # paper (released configs: 1e-3)
gamma: 1.0
gae_lambda: 0.95
vf_coef: 0.5
ent_coef: 0.01
max_grad_norm: 0.5
num_minibatches: 4
epochs: 4
clip_epsilon: 0.2
hidden: 64
timeout_terminal: true     # time-limit ends count as terminal in the value targets
obs_norm: false            # running observation normalisation (VecNormalize)

controller_settings: {}    # overrides of the controller's PPO defaults (bound, scale, gains)
env_settings: {}           # task env settings (hole_clearance_m, physics_steps_per_substep)

window: 100                # episodes in the rolling score
criterion: 0.8             # success criterion on the rolling score
also_windows: []           # more windows whose steps to criterion summary.json records
                           # (e.g. [500]); stop_at_criterion then waits for all of them
stop_at_criterion: false   # an agent stops (summary written) once it reaches the criterion
exit_on_agent_stop: false  # with stop_at_criterion: then checkpoint the others and exit (the
                           # sweep resumes them as fewer agents, which is cheaper)
checkpoint_interval: 50000 # environment steps between checkpoints
num_collectors: 0          # 0: collect in this process; k: k worker processes
torch_threads: 1           # intra-op threads; small networks run fastest on one
portable: false            # the same numbers on any x86-64 CPU with AVX2 (x1.01 CPU here)
                           # (torchrl_actionspaces/training/portable.py, docs/reproducibility.md)
video_interval: 0          # environment steps between videos in videos/step<N>.mp4 (0: off)
progress: true
logger:
  backend: csv             # csv | wandb (offline) | none
  project: torchrl-actionspaces
