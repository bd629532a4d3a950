# The paper's TD3 baseline: baseline (31-d) state, fixed reward.
base: ours.yaml           # every value not set here is ours.yaml's
name: td3
env:
  state_space: baseline
  reward_schedule: fixed
agent:
  algo: td3
  policy_delay: 2
  target_noise: 0.2
  noise_clip: 0.5
  explore_noise: 0.1
