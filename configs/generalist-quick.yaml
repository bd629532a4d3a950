# What `python -m navjax.train` trains (ours): generalist-ring.yaml (a learned correction
# to the plan follower, on the plan whose grown ring costs instead of closing the way,
# on the broad mix of generalist.yaml) in a quarter of its steps, with an episode pool
# sized for its long episodes. On its mix the correction's held-out Rs is flat from the
# first held-out evaluation on (70.5% at 64k steps, 71.0% at 1 M;
# results/soft/ring-single/); a chunk of these episodes resets 36-60 of them, and the
# pool of 512 took half of each chunk to draw (docs/speed.md, "A pool sized for long
# episodes"). Its stop rule reads held-out episodes of the mix, never suites/heldout/.
base: generalist-ring.yaml
name: generalist-quick
train:
  total_env_steps: 256000
  reset_pool: 96            # ours: 32 first episodes, then at most about 60 a chunk
  heldout_every: 8          # ours: at 128k and 256k steps; each takes 5-8 s here
