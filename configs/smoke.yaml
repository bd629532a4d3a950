# Seconds, for tests: a few chunks on an easy scene.
name: smoke
env:
  num_envs: 8
  episode_budget: 50
  params:
    num_cylinders: 8
    num_boxes: 8
agent:
  hidden: [32, 32]
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  n_step: 1
  batch_size: 32
  buffer_size: 4096
train:
  total_env_steps: 1600
  learning_starts: 200
  updates_per_iter: 1
  iters_per_chunk: 50
  checkpoint_every: 2
  eval_episodes: 20
  heldout_every: 0          # the tests turn the held-out evaluation and its stop on
  target_success: 0
