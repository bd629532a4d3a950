# The paper's own settings (SPEC 6): one environment, 400 episodes, replay buffer
# 10,000, batch 512, two hidden layers of 256, E_max = 400. Slow on a CPU, and the
# small buffer learns poorly here; kept to compare against.
base: ours.yaml           # every value not set here is ours.yaml's
name: paper
env:
  num_envs: 1
  episode_budget: 400
agent:
  hidden: [256, 256]
  batch_size: 512
  buffer_size: 10000
train:
  max_episodes: 400
  total_env_steps: 200000   # an upper bound: 400 episodes of at most 500 steps
  learning_starts: 1000
  updates_per_iter: 1
  iters_per_chunk: 1000
  checkpoint_every: 10
