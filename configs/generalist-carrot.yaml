# The generalist (generalist.yaml) flying to a carrot on the planned way (ours): the
# proposed 83-d state with its goal distance and bearing read to a point 3 m down the
# way that the map of what the LiDAR has seen plans round the obstacles
# (env.state_space: carrot, navjax.env.plan.carrot), not to the goal itself. The
# policy stays a reactive flier among clutter and movers; the plan leads it round
# walls, along shelves and out of dead ends.
base: generalist.yaml
name: generalist-carrot
env:
  state_space: carrot
train:
  total_env_steps: 1000000
