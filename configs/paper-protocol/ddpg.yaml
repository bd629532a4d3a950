# The paper's DDPG baseline (31-d state, fixed reward) in the paper's data regime.
base: sac.yaml
name: pp-ddpg
agent:
  algo: ddpg
