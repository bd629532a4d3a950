# A generalist (ours): the fast recipe (fast.yaml) trained on a broad mix of scene
# families instead of the one training scene: the paper's clutter (92-210 obstacles)
# and movers (0.05-0.3 m/s), and the structured layouts of navjax.env.layouts (walls,
# shelves, corridors, rooms, cups and dead ends, with clutter or movers). Its stop rule
# reads held-out episodes drawn from this same mix (train.eval_scenario: mix), never
# the held-out suite of suites/heldout/. The distance reward reads the geodesic
# distance (the way around the static obstacles, navjax.env.geodesic; ours): on the
# mix it beat the straight line, 39.2% against 34.2% Rs after 2 M steps (measured before
# the obstacles' fix that opened the walls of this mix: docs/generalisation.md).
base: fast.yaml
name: generalist
env:
  params:
    reward_distance: geodesic
  mix:
    - scenario: train
      weight: 0.2
      num_cylinders: 105
      num_boxes: 105
      min_active_fraction: 0.43
    - scenario: dynamic-5
      weight: 0.15
      obstacle_speed: 0.05
      obstacle_speed_max: 0.3
    - {scenario: wall-clutter, weight: 0.1}
    - {scenario: shelves-clutter, weight: 0.1}
    - {scenario: corridor-clutter, weight: 0.1}
    - {scenario: rooms-clutter, weight: 0.1}
    - {scenario: cup-clutter, weight: 0.075}
    - {scenario: dead-end, weight: 0.075}
    - {scenario: shelves-movers, weight: 0.1}
train:
  eval_scenario: mix
  target_success: 90        # ours: held-out Rs on the mix, confirmed on 1,000 episodes
