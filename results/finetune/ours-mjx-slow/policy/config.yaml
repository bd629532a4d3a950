name: ours-mjx-slow
seed: 0
run_dir: runs
env:
  scenario: train
  num_envs: 32
  state_space: proposed
  reward_schedule: dynamic
  episode_budget: 8000.0
  dynamics: mjx
  params: {}
  mix:
  - scenario: train
    weight: 1
  - scenario: dynamic-5
    weight: 1
    obstacle_speed: 0.05
    obstacle_speed_max: 0.2
agent:
  algo: sac
  hidden:
  - 128
  - 128
  actor_lr: 0.0001
  critic_lr: 0.0001
  alpha_lr: 0.0003
  gamma: 0.99
  tau: 0.005
  batch_size: 256
  buffer_size: 1000000
  init_alpha: 1.0
  target_entropy: -2.0
  policy_delay: 2
  target_noise: 0.2
  noise_clip: 0.5
  explore_noise: 0.1
  reward_scale: 1.0
  critic_layer_norm: false
  n_step: 1
  crossq: false
  critic_bins: 0
  value_min: -500.0
  value_max: 1500.0
train:
  total_env_steps: 256000
  max_episodes: 0
  learning_starts: 20000
  updates_per_iter: 2
  iters_per_chunk: 500
  checkpoint_every: 20
  eval_episodes: 1000
  eval_scenario: train
  eval_seed: 1000003
  heldout_every: 4
  heldout_episodes: 200
  heldout_seed: 2000003
  target_success: 95.0
  time_budget_s: 0.0
  devices: 1
