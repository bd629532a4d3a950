# The plan generalist (generalist-plan.yaml) as a correction to the plan follower
# (ours): the command flown is clip(follow + residual * action), where follow is the
# classical plan follower's command (navjax.env.plan.follow, navjax.classical) and the
# action the policy's. It starts from the follower's flight and learns where to leave
# it (movers, tight gaps). env.params.residual: 1.0 lets the policy reach any command.
base: generalist-plan.yaml
name: generalist-residual
env:
  params:
    residual: 1.0
