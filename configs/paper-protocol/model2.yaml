# The paper's model 2 (proposed state, model 2's reward schedule) in the paper's data regime.
base: ours.yaml
name: pp-model2
env:
  reward_schedule: model2
