# The paper's SAC baseline: baseline (31-d) state, fixed reward; training as ours.yaml.
base: ours.yaml           # every value not set here is ours.yaml's
name: sac
env:
  state_space: baseline
  reward_schedule: fixed
