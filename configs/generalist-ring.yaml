# The residual generalist (generalist-residual.yaml) on a plan whose grown ring costs
# instead of closing the way (ours): the seen cells grown by 2 cells (0.5 m), the ring
# costing 3 times a step's length out of it (1 + plan_inflate_cost) rather than being
# closed, so that the way keeps off what it passes where it can and still leads through
# an opening narrower than the ring. Chosen on the mix with the plan follower alone
# (results/follower-ring.md): 70.4% against 63.2% with the ring closed.
base: generalist-residual.yaml
name: generalist-ring
env:
  params:
    plan_inflate: 2
    plan_inflate_cost: 2.0
