# navjax's own model (not the paper's method): SAC + proposed state + dynamic reward,
# trained on a mixture instead of the single training scene: each episode draws
# 92-210 obstacles (46-105 of each kind) and one obstacle speed in [0, 0.25] m/s with
# random headings, so that one policy covers the density and the dynamic scenes.
name: navjax
env:
  params:
    num_cylinders: 105
    num_boxes: 105
    min_active_fraction: 0.43
    obstacle_speed_max: 0.25
    obstacle_direction: any
train:
  total_env_steps: 3000000
