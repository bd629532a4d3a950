# The paper's TD3 baseline (31-d state, fixed reward) in the paper's data regime.
base: sac.yaml
name: pp-td3
agent:
  algo: td3
