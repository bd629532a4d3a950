# The paper's Model 1: SAC + proposed state + the conservative fixed reward.
base: ours.yaml           # every value not set here is ours.yaml's
name: model1
env:
  reward_schedule: model1
