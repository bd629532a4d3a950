# The paper's model 1 (proposed state, model 1's reward schedule) in the paper's data regime.
base: ours.yaml
name: pp-model1
env:
  reward_schedule: model1
