# A longer horizon on uniform resets (this project's choice: seed 000 gives no K, its
# "uniform" is the lower level's initial state distribution mu_0, and it names none of the
# compared methods): K = 10 shifts (dx, dy) per outer episode from
# uniform resets over the target box [-0.25, 0.25]^2, R = J - lambda_cost ||(dx, dy)||
# (lambda_cost = 25, the default), two lane groups as Ray actors (one per core of a 2-core
# machine). Sized so that the comparison of configs/paper.yaml's figure,
#   python scripts/compare.py --config-name paper --seeds 0 1 2 --out docs/paper --runs runs/paper
# (4 configurators x 3 seeds = 12 runs), takes under 2 hours on 2 CPU cores: one outer
# iteration (4 lanes x 10 outer steps x 100 inner frames, two groups in parallel) measured
# 10 s on a loaded 2-core machine, the grid reference 4 s, building the Ray actors 13 s:
# about 8.6 min per run of 45 iterations, 1.7 h for the 12 (docs/benchmarks.md). Measured with
# --executor ray (2 runs at a time): 7654 s for the 12 while the cost sweep shared the cores;
# the last pair, alone, 8.7 min (about 52 min for the 12 on a quiet machine); docs/paper/.
defaults:
  - default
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
