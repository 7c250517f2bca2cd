# The comparison behind docs/comparison.png: the default experiment, shortened, once per
# configurator and seed (scripts/compare.py sets trainer.configurator and trainer.seed).
# docs/comparison.png and .csv were measured at the former upper.lambda_cost = 0.5; pass
# `-- upper.lambda_cost=0.5` to scripts/compare.py to repeat them.
defaults:
  - default
  - former_learners         # the learners these results were measured with
  - _self_

run_dir: runs/compare

trainer:
  final_evaluation: false  # the former default (this config's results)
  warmup_frames: 0  # the former default (this config's results)
  lanes: 4  # the former default (this config's results)
  outer_iterations: 10
  oracle_every: 5
  figure_every: 0
  progress: false

upper:
  phase_frames: 250  # the former default (this config's results)

ppo:
  init_log_std: -0.5  # the former default (this config's results)
  action: continuous  # the former default (this config's results)

sac:
  utd_ratio: 0.5  # the former default (this config's results)
