# The fast recipe (`python -m navjax.train --config configs/fast.yaml`): the paper's
# proposed model (SAC + proposed 83-d state + dynamic reward) with navjax's settings for
# a CPU, on the training scene, trained until the deterministic policy's held-out
# success rate reaches 95% (confirmed on 1,000 fresh episodes) or 2 M environment
# steps. These values equal the schema's defaults in navjax/config/schema.py; they are
# spelled out here to be read and copied. The recipe was chosen by time to held-out 95%
# (benchmarks/time_to_success.py; docs/speed.md, "Time to a good policy"). (ours) marks
# a choice the paper does not make.
name: fast
seed: 0
run_dir: runs
env:
  scenario: train
  num_envs: 32              # ours: the paper trained one environment
  state_space: proposed
  reward_schedule: dynamic
  episode_budget: 8000      # E_max, ours (paper 400)
  dynamics: kinematic       # ours: or mjx, a rigid-body quadrotor (navjax.mjx)
  params: {}
agent:
  algo: sac
  hidden: [64, 64]          # ours: 2 x 64 (SPEC: 2 x 256)
  actor_lr: 1.0e-3          # ours (SPEC: 3e-4)
  critic_lr: 1.0e-3         # ours (SPEC: 3e-4)
  alpha_lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  batch_size: 256           # paper 512
  buffer_size: 1000000      # paper 10,000
  init_alpha: 1.0
  target_entropy: -2.0
  policy_delay: 2
  target_noise: 0.2
  noise_clip: 0.5
  explore_noise: 0.1
  reward_scale: 1.0
  critic_layer_norm: false  # ours
  n_step: 5                 # ours: 5-step returns (SPEC: 1)
  crossq: false             # ours: CrossQ critics (batch renorm, no target network)
  critic_bins: 0            # ours: >= 2 for distributional (HL-Gauss) critics
  value_min: -500.0         # the histogram's range, in return units
  value_max: 1500.0
  gru: 0                    # ours: > 0 for a recurrent learner, a GRU of this many units
  seq_len: 16               # with gru: trained positions per sampled sequence
  burn_in: 8                # with gru: steps unrolled first, without gradient
train:
  total_env_steps: 2000000  # at most
  max_episodes: 0
  learning_starts: 5000
  updates_per_iter: 2
  iters_per_chunk: 500
  reset_pool: 512           # ours: the fresh episodes of a chunk's resets, drawn before it
  checkpoint_every: 20
  eval_episodes: 1000
  eval_scenario: train
  eval_seed: 1000003
  heldout_every: 4          # ours: the held-out evaluation every 4 chunks (64k steps)
  heldout_episodes: 200
  heldout_seed: 2000003
  target_success: 95        # ours: stop at held-out Rs 95%, confirmed on 1,000 episodes
  time_budget_s: 0
  devices: 1
