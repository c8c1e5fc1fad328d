# TD3 (Fujimoto et al., 2018): the paper's settings; the study's environment settings,
# networks (64 x 64), buffer and reward scale. Override any key: python recipes/td3.py task=pushing
task: hammer               # peg_insertion | hammer | pushing
controller: impedance      # torque | joint_pd | inverse_dynamics | impedance | osc | variable_impedance
seed: 0                    # one agent; seeds overrides it
seeds: null                # e.g. 0-4 or 0,3,7: one agent per seed in this process
profile: paper             # paper | released | reproduction (torchrl_actionspaces/training/profiles.py)
released: ""               # differences switched to their released value, e.g. sac_reward_scale,budget
paper: ""                  # differences switched to their paper value
total_frames: 250000       # environment (policy) steps
output_dir: null           # seed<k>/ inside for each seed; null: the cell's own,
                           # runs/<algorithm>_<task>_<controller>_<profile>
resume: false              # continue from the latest checkpoint in output_dir
overwrite: false           # replace the run in output_dir (without it, or resume,
                           # a seed directory that holds a run is refused)

num_envs: 1                # one environment, as released
frames_per_batch: 1        # environment steps between updates
utd_ratio: 1               # gradient steps per environment step
learning_starts: 1000      # uniform random actions before this many steps (paper)
buffer_size: 50000
batch_size: 100            # paper
lr: 1.0e-3                 # actor and critics (paper)
gamma: 0.99
tau: 0.005                 # Polyak averaging of the target actor and critics
exploration_noise: 0.1     # collector's Gaussian noise on the normalised action
target_noise: 0.2          # target policy smoothing noise ...
noise_clip: 0.5            # ... clipped to +-noise_clip
policy_delay: 2            # an actor and target update every policy_delay critic updates
hidden: 64
reward_scale: null         # null: SAC's rule, 100 on hammering (released), 1 elsewhere
timeout_terminal: true     # time-limit ends count as terminal in the value targets
obs_norm: false            # running observation normalisation

controller_settings: {}    # overrides of the controller's squashed defaults (bound, scale, gains)
env_settings: {}           # task env settings

window: 100                # episodes in the rolling score
criterion: 0.8             # success criterion on the rolling score
also_windows: []           # more windows whose steps to criterion summary.json records
                           # (e.g. [500]); stop_at_criterion then waits for all of them
stop_at_criterion: false   # an agent stops (summary written) once it reaches the criterion
exit_on_agent_stop: false  # with stop_at_criterion: then checkpoint the others and exit (the
                           # sweep resumes them as fewer agents, which is cheaper)
checkpoint_interval: 25000 # environment steps between checkpoints (replay buffer included)
num_collectors: 0          # 0: collect in this process; k: k worker processes
torch_threads: 1           # intra-op threads; small networks run fastest on one
compile: true              # the gradient step as one torch.compile'd graph (its first
                           # call compiles: minutes cold, ~20 s cached); false: eager
portable: false            # the same numbers on any x86-64 CPU with AVX2 (x1.17 CPU here)
                           # (torchrl_actionspaces/training/portable.py, docs/reproducibility.md)
log_interval: 1000          # environment steps between loss logs
video_interval: 0          # environment steps between videos in videos/step<N>.mp4 (0: off)
progress: true
logger:
  backend: csv             # csv | wandb (offline) | none
  project: torchrl-actionspaces
