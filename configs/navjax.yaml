# navjax's own model (not the paper's method): SAC + proposed state + dynamic reward,
# trained on a mix of the two kinds of test scene instead of the single training scene.
# Each episode draws one of two families:
#   dense and static (weight 0.6): the training scene's start and goals with 92-210
#     obstacles (46-105 of each kind), covering density-1 to density-5;
#   sparse and moving (weight 0.4): the dynamic scenes' start, goal and 30 obstacles in
#     |y| <= 5 m, moving along +-x at one speed per episode uniform in [0, 0.25] m/s,
#     covering dynamic-1 to dynamic-5 with a margin.
name: navjax
env:
  mix:
    - scenario: train
      weight: 0.6
      num_cylinders: 105
      num_boxes: 105
      min_active_fraction: 0.43
    - scenario: dynamic-5
      weight: 0.4
      obstacle_speed: 0.0
      obstacle_speed_max: 0.25
train:
  total_env_steps: 3000000
