# The paper's DDPG baseline: baseline (31-d) state, fixed reward, Gaussian noise 0.1.
name: ddpg
env:
  state_space: baseline
  reward_schedule: fixed
agent:
  algo: ddpg
  explore_noise: 0.1
