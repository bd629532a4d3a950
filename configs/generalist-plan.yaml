# The generalist (generalist.yaml) with the planned way (ours): the proposed state and
# then how a way to the goal, planned on the map that the LiDAR has built, falls
# around the UAV (env.state_space: plan, navjax.env.plan; 100 entries). On its
# training families it beat the proposed state in both of two seeds (mean Rs over the
# seven structured families, 200 episodes each: 32.4 and 36.4 against 25.0 and 23.7);
# on its mix by -0.4 and +8.0 points; it trains at about 0.57 times the speed.
base: generalist.yaml
name: generalist-plan
env:
  state_space: plan
