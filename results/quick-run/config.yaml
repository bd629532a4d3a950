name: generalist-quick
seed: 0
run_dir: runs
env:
  scenario: train
  num_envs: 32
  state_space: plan
  reward_schedule: dynamic
  episode_budget: 8000.0
  dynamics: kinematic
  params:
    reward_distance: geodesic
    residual: 0.3
    plan_inflate: 2
    plan_inflate_cost: 2.0
  mix:
  - scenario: train
    weight: 0.2
    num_cylinders: 105
    num_boxes: 105
    min_active_fraction: 0.43
  - scenario: dynamic-5
    weight: 0.15
    obstacle_speed: 0.05
    obstacle_speed_max: 0.3
  - scenario: wall-clutter
    weight: 0.1
  - scenario: shelves-clutter
    weight: 0.1
  - scenario: corridor-clutter
    weight: 0.1
  - scenario: rooms-clutter
    weight: 0.1
  - scenario: cup-clutter
    weight: 0.075
  - scenario: dead-end
    weight: 0.075
  - scenario: shelves-movers
    weight: 0.1
agent:
  algo: sac
  hidden:
  - 64
  - 64
  actor_lr: 0.001
  critic_lr: 0.001
  alpha_lr: 0.0003
  gamma: 0.99
  tau: 0.005
  batch_size: 256
  buffer_size: 1000000
  init_alpha: 0.05
  target_entropy: -2.0
  policy_delay: 2
  target_noise: 0.2
  noise_clip: 0.5
  explore_noise: 0.1
  reward_scale: 1.0
  critic_layer_norm: false
  n_step: 5
  crossq: false
  critic_bins: 0
  value_min: -500.0
  value_max: 1500.0
  gru: 0
  seq_len: 16
  burn_in: 8
  imitation: 0.0
  imitation_filter: true
train:
  total_env_steps: 256000
  max_episodes: 0
  learning_starts: 5000
  guide: 0.0
  guide_steps: 0
  guide_movers: true
  penalty_from: 1.0
  penalty_steps: 0
  updates_per_iter: 2
  iters_per_chunk: 500
  reset_pool: 96
  checkpoint_every: 20
  eval_episodes: 1000
  eval_scenario: mix
  eval_seed: 1000003
  heldout_every: 8
  heldout_episodes: 200
  heldout_seed: 2000003
  target_success: 90.0
  time_budget_s: 0.0
  devices: 1
