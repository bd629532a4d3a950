# The paper's data regime (SPEC 6) for its proposed model, with navjax's default
# learner size: one environment, a 10,000-transition replay buffer, one update per
# environment step, E_max = 400, and 400 episodes (benchmarks/paper_protocol.py runs
# each model on to the larger budgets of its --episodes). Networks of 2 x 64 (the
# default run's; SPEC: 2 x 256) and batches of 256 (SPEC: 512), so that six models of
# five seeds train in under an hour on a 2-core CPU; paper-width.yaml has the paper's
# own. Everything else is ../ours.yaml's.
base: ../ours.yaml
name: pp-ours
env:
  num_envs: 1
  episode_budget: 400
agent:
  hidden: [64, 64]
  buffer_size: 10000
train:
  max_episodes: 400
  total_env_steps: 2000000  # an upper bound: the episodes decide
  learning_starts: 1000
  updates_per_iter: 1
  iters_per_chunk: 250
  checkpoint_every: 0
