# @package _global_
# gymnasium's InvertedPendulum-v5 made configurable by a space written as data: the pole's
# mass (kg; nominal 5.02) and gravity's z component (m/s^2; nominal -9.81). Each parameter
# is a MuJoCo field (docs/extending.md, "A configuration space"), checked against the model
# before any work.
env:
  id: InvertedPendulum-v5
  space:
    - {field: body_mass, target: pole, low: 2.0, high: 10.0, name: pole_mass}
    - {field: gravity, index: 2, low: -14.81, high: -4.81, name: gravity_z}
  config: null
  sparse: false
  success_radius: 0.01
  target: null
  max_episode_steps: 100     # J is at most 100 (+1 per frame the pole stays up)
upper:                       # the fields that depend on this env's scale
  low: null                  # null: the space's bounds
  high: null
  max_shift: [1.0, 1.25]     # one grid cell per outer step: a 9 x 9 grid over the box
  start_config: [5.0, -9.81] # the grid point of the model's own physics
  cost_weights: [1.0, 0.8]   # one mass step costs as much as one gravity step
  lambda_cost: 2.0           # a step costs 2 against J of up to 100
