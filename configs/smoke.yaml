# Seconds: the whole nested loop once over, tiny everything.
#   python scripts/train_bilevel.py --config-name smoke run_dir=/tmp/smoke
defaults:
  - default
  - former_learners         # the learners these results were measured with
  - _self_

run_dir: runs/smoke

upper:
  horizon: 2
  phase_frames: 50

ppo:
  init_log_std: -0.5  # the former default (this config's results)
  action: continuous  # the former default (this config's results)
  epochs: 2
  minibatch_size: 4

sac:
  utd_ratio: 0.5  # the former default (this config's results)
  actor_hidden: [32, 32]
  critic_hidden: [32, 32]
  batch_size: 32
  init_random_frames: 50
  frames_per_batch: 50
  buffer_size: 10000

trainer:
  final_evaluation: false  # the former default (this config's results)
  warmup_frames: 0  # the former default (this config's results)
  outer_iterations: 2
  lanes: 2
  eval_episodes: 1
  oracle_grid: 3
  oracle_every: 1
  figure_every: 1
  progress: false
