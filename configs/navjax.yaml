# navjax's own model (not the paper's method): SAC + proposed state + dynamic reward,
# trained on a mix of the two kinds of test scene instead of the single training scene,
# for the same 2 M steps as the paper's models. Each episode draws one of two families
# (weight 0.5 each):
#   dense and static: the training scene's start and goals with 92-210 obstacles
#     (46-105 of each kind), covering density-1 to density-5;
#   sparse and moving: the dynamic scenes' start, goal and 30 obstacles in |y| <= 5 m,
#     moving along +-x at one speed per episode uniform in [0.05, 0.3] m/s, so that
#     fast crossings (dynamic-4 and -5) are common in training.
base: ours.yaml           # every value not set here is ours.yaml's
name: navjax
env:
  mix:
    - scenario: train
      weight: 0.5
      num_cylinders: 105
      num_boxes: 105
      min_active_fraction: 0.43
    - scenario: dynamic-5
      weight: 0.5
      obstacle_speed: 0.05
      obstacle_speed_max: 0.3
