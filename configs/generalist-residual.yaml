# The plan generalist (generalist-plan.yaml) as a correction to the plan follower
# (ours): the command flown is clip(follow + residual * action), where follow is the
# classical plan follower's command (navjax.env.follower.follow, navjax.classical) and the
# action the policy's. It starts from the follower's flight and learns small changes
# to it. A weight of 1.0 with the usual initial temperature lost to the follower on
# the mix (43.1 and 38.5% against 52.8%); 0.3 with a low initial temperature, so that
# the early exploration stays near the follower, beat it (55.4 and 55.2%), in 1 M steps.
base: generalist-plan.yaml
name: generalist-residual
env:
  params:
    residual: 0.3
agent:
  init_alpha: 0.05
train:
  total_env_steps: 1000000
