# A longer horizon on uniform resets (this project's choice: seed 000 gives no K, its
# "uniform" is the lower level's initial state distribution mu_0, and it names none of the
# compared methods): K = 10 shifts (dx, dy) per outer episode from
# uniform resets over the target box [-0.25, 0.25]^2, R = J - lambda_cost ||(dx, dy)||
# (lambda_cost = 25, the default), two lane groups as Ray actors (one per core of a 2-core
# machine). Sized so that the comparison of configs/paper.yaml's figure,
#   python scripts/compare.py --config-name paper --seeds 0 1 2 --out docs/paper --runs runs/paper
# (4 configurators x 3 seeds = 12 runs), fits a few hours on 2 CPU cores (the inner phases'
# time against upper.phase_frames=250: table `levers` of docs/benchmarks.md).
defaults:
  - default
  - former_learners         # the learners these results were measured with
  - _self_

run_dir: runs/paper
executor: ray

inner:
  lane_groups: 2             # 2 lanes per group, one SAC (128, 128) each

ray:
  num_cpus: 2
  cpus_per_actor: 1
  threads_per_actor: 1

upper:
  horizon: 10
  phase_frames: 100
  reset_mode: uniform

ppo:
  init_log_std: -0.5  # the former default (this config's results)
  action: continuous  # the former default (this config's results)
  epochs: 10
  minibatch_size: 20         # the batch is lanes x K = 40 outer transitions

trainer:
  final_evaluation: false  # the former default (this config's results)
  warmup_frames: 0  # the former default (this config's results)
  outer_iterations: 45
  lanes: 4
  eval_episodes: 4
  reference_episodes: 8      # 4 per group
  oracle_grid: 0             # spacing = upper.max_shift (11 x 11)
  oracle_every: 5
  figure_every: 5

sac:
  utd_ratio: 0.5  # the former default (this config's results)
