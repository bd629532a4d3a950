# The paper's SAC baseline: baseline (31-d) state, fixed reward; training as ours.yaml.
name: sac
env:
  state_space: baseline
  reward_schedule: fixed
