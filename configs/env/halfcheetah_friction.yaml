# @package _global_
# HalfCheetah-v5 with the ground friction configurable (every geom's sliding friction in
# [0.1, 1.2], nominal 0.4): a 1-D configuration.
#   python scripts/train_bilevel.py env=halfcheetah_friction
env:
  id: HalfCheetah-v5
  space:                     # the same as envs.halfcheetah_friction_space
    - {field: geom_friction, target: "*", low: 0.1, high: 1.2, name: friction}
  config: null
  # sparse, success_radius, target: scripts/train_sac.py's Reacher only (env.id null)
  sparse: false
  success_radius: 0.01
  target: null
  max_episode_steps: 200     # of HalfCheetah-v5's 1000, for this CPU's budget
upper:
  low: [0.1]
  high: [1.2]
  max_shift: [0.11]          # the oracle's grid of 11 points
  start_config: [0.4]        # the nominal friction
  cost_weights: null
  lambda_cost: 25.0          # a friction step costs 25 * 0.11 = 2.75 (J: a 200-frame return)
