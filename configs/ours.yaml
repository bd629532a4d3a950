# The paper's proposed model, SAC + proposed (83-d) state + dynamic reward, with the
# settings that made results/ (2 M steps, about 6-7 minutes on a 2-core CPU). The
# paper's other models (sac, td3, ddpg, model1, model2) and navjax's own start from
# this file (their `base`), so every value is spelled out here: they do not move when
# the schema's defaults (the fast recipe of `python -m navjax.train`) do.
# (ours) marks a choice the paper does not make.
name: ours
seed: 0
run_dir: runs
env:
  scenario: train
  num_envs: 32              # ours: the paper trained one environment
  state_space: proposed
  reward_schedule: dynamic
  episode_budget: 8000      # E_max, ours: about the episodes this run completes (paper 400)
  params: {}
agent:
  algo: sac
  hidden: [128, 128]        # ours: 2 x 128 for speed on a CPU (SPEC: 2 x 256)
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  alpha_lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  batch_size: 256           # paper 512
  buffer_size: 1000000      # paper 10,000: far too small to learn here (docs/training.md)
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
  total_env_steps: 2000000
  max_episodes: 0
  learning_starts: 5000
  updates_per_iter: 2
  iters_per_chunk: 500
  checkpoint_every: 20
  eval_episodes: 1000
  eval_scenario: train
  eval_seed: 1000003
  heldout_every: 0
  heldout_episodes: 200
  heldout_seed: 2000003
  target_success: 0
  time_budget_s: 0
  devices: 1
