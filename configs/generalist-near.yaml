# The residual generalist (generalist-residual.yaml) with a weight that grows near
# obstacles (ours): the policy's correction weighs 0.3 while the nearest LiDAR hit is
# at least 1 m away and rises linearly to 1 as it nears, so that the learner can turn
# the plan follower out of a mover's path.
base: generalist-residual.yaml
name: generalist-near
env:
  params:
    residual_near: 1.0
