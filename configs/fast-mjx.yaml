# Fine-tuning the default run on the rigid-body quadrotor (ours):
#   python -m navjax.train --init-from runs/fast --config configs/fast-mjx.yaml
# The default run's settings, flown by the MJX quadrotor (env.dynamics=mjx), on a mix
# of the training scene and moving obstacles: fine-tuned on the static training scene
# alone, the default run lost 25 points of Rs on dynamic-5 (results/sim2sim.md). It
# stops, as the default run does, at a held-out Rs of 95% (on the quadrotor), confirmed.
base: fast.yaml
name: fast-mjx
env:
  dynamics: mjx
  mix:
    - scenario: train
      weight: 1
    - scenario: dynamic-5
      weight: 1
      obstacle_speed: 0.05      # each episode's speed uniform in [0.05, 0.2] m/s
      obstacle_speed_max: 0.2
