# The full experiment of seed 000 (hours on a CPU): the target box [-0.25, 0.25]^2,
# shifts (dx, dy), R = J - lambda_cost ||(dx, dy)||, SAC inner phases of 2000 frames.
defaults:
  - default
  - _self_

run_dir: runs/paper

upper:
  horizon: 10
  inner_frames: 2000
  reset_mode: uniform
  lambda_cost: 0.5

ppo:
  epochs: 10
  minibatch_size: 64
  lr: 3.0e-4

sac:
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]
  batch_size: 256
  init_random_frames: 5000
  utd_ratio: 1.0
  buffer_size: 1000000

trainer:
  outer_iterations: 200
  lanes: 8
  eval_episodes: 5
  oracle_grid: 0             # spacing = upper.max_shift (11 x 11)
  oracle_every: 10
  figure_every: 10
