# The cost sweep of scripts/sweep_cost.py: the default experiment (4 lanes, K = 4, start
# (-0.2, -0.2), SAC (128, 128)) with shorter inner phases, a grid reference of 8 episodes per
# point and 40 outer iterations, run once per lambda_cost, configurator, seed and variant
# (sweep_cost.py sets upper.lambda_cost, trainer.configurator, trainer.seed, the variant's
# upper.inner_reset and upper.features, and inner_init: a SAC pretrained on random targets,
# which both variants start from).
defaults:
  - default
  - former_learners         # the learners these results were measured with
  - _self_

run_dir: runs/sweep_cost

upper:
  phase_frames: 100         # N: fine-tuning phases of a pretrained learner

trainer:
  warmup_frames: 0  # the former default (this config's results)
  lanes: 4  # the former default (this config's results)
  outer_iterations: 40
  oracle_every: 5
  reference_episodes: 8     # per grid point; outer/J_grid_stderr vs outer/J_grid_neighbour_diff
  figure_every: 0
  keep_checkpoints: 1
  progress: false

ppo:
  init_log_std: -0.5  # the former default (this config's results)
  action: continuous  # the former default (this config's results)

sac:
  utd_ratio: 0.5  # the former default (this config's results)
