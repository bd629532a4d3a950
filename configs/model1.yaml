# The paper's Model 1: SAC + proposed state + the conservative fixed reward.
name: model1
env:
  reward_schedule: model1
