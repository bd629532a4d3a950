# The paper's Model 2: SAC + proposed state + the radical fixed reward.
base: ours.yaml           # every value not set here is ours.yaml's
name: model2
env:
  reward_schedule: model2
