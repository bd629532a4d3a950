# The paper's Model 2: SAC + proposed state + the radical fixed reward.
name: model2
env:
  reward_schedule: model2
