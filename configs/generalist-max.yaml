# The residual generalist (generalist-residual.yaml) with a weight that grows with the
# correction (ours): each component of the policy's correction weighs 0.3 while small
# and rises linearly with its size to 2 at full size, so that the learner keeps to
# small changes of the plan follower's command where they serve, and can take the
# command over (stop, turn away) by pushing hard, as a mover's path needs.
base: generalist-residual.yaml
name: generalist-max
env:
  params:
    residual_max: 2.0
