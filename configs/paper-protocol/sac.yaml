# The paper's SAC baseline (31-d state, fixed reward) in the paper's data regime.
base: ours.yaml
name: pp-sac
env:
  state_space: baseline
  reward_schedule: fixed
