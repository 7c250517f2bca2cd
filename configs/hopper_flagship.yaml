# The second flagship (scripts/physics_experiment.py): PPO configures Hopper-v5's torso mass
# and floor friction (configs/env/hopper_physics.yaml: a 7 x 6 grid of physics, shifts of
# 1 kg and 0.34 friction, episodes of 200 frames) for a SAC agent pretrained at the start
# physics (3.5 kg, 0.98), under the cooperative objective (the physics where the agent does
# best, net of the cost) and the adversarial one (where it fails), beside the grid oracle
# (exact bi-level VI on the grid: under the adversarial objective, the grid search's worst
# case). Stationary upper MDP: every outer episode starts from the pretrained agent, which
# adapts for N = 200 frames to each physics the configurator sets before J is measured.
defaults:
  - default
  - override env: hopper_physics
  - _self_

run_dir: runs/hopper_flagship

upper:
  horizon: 3                # K
  inner_frames: 200         # N: one episode's worth of adaptation per outer step
  lambda_cost: 25.0         # a mass or friction step costs 25 * 0.34 = 8.5 (J: a 200-frame return)
  inner_reset: per_episode  # J depends on the physics sequence only (seed 000's stationary case)
  features: [time]

sac:
  init_random_frames: 0     # warm-started by inner_init
  utd_ratio: 0.5

trainer:
  outer_iterations: 25
  lanes: 2
  eval_episodes: 2
  reference_episodes: 4     # per grid point (42 points)
  oracle_every: 5
  figure_every: 5
  keep_checkpoints: 1
  progress: false
