# The paper's DDPG baseline: baseline (31-d) state, fixed reward, Gaussian noise 0.1.
base: ours.yaml           # every value not set here is ours.yaml's
name: ddpg
env:
  state_space: baseline
  reward_schedule: fixed
agent:
  algo: ddpg
  explore_noise: 0.1
