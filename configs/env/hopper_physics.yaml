# @package _global_
# Hopper-v5 with its torso mass (kg) and floor friction configurable: mass in [1.5, 7.5],
# nominal 3.665; the sliding friction of every geom in [0.3, 2.0] (the space as data,
# docs/extending.md; the same as envs.hopper_physics_space, the name "hopper_physics"). For train_bilevel.py the upper section
# below is the configurator's box; train_sac.py uses the env section only (env.config: a
# fixed configuration, null = the model's own).
#   python scripts/train_bilevel.py env=hopper_physics
#   python scripts/train_sac.py env=hopper_physics env.config=[6.0,0.5]
env:
  id: Hopper-v5
  space:
    - {field: body_mass, target: torso, low: 1.5, high: 7.5, name: torso_mass}
    - {field: geom_friction, target: "*", low: 0.3, high: 2.0, name: friction}
  config: null
  # sparse, success_radius, target: scripts/train_sac.py's Reacher only (env.id null)
  sparse: false
  success_radius: 0.01
  target: null
  max_episode_steps: 200     # of Hopper-v5's 1000: episodes this CPU can afford in J's evaluations
upper:
  low: [1.5, 0.3]            # the box is the space's bounds
  high: [7.5, 2.0]
  max_shift: [1.0, 0.34]     # per outer step: 1 kg, 0.34 friction (the oracle's 7 x 6 grid spacing)
  start_config: [3.5, 0.98]  # a grid point next to the nominal physics (3.665 kg, 0.9-1.0)
  cost_weights: [0.34, 1.0]  # one mass step costs as much as one friction step
  lambda_cost: 25.0           # a mass or friction step costs 25 * 0.34 = 8.5 (J: a 200-frame return)
