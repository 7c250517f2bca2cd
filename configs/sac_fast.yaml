# The fast dense-Reacher settings of the time-to-solve benchmark (scripts/bench_inner.py):
# small nets, higher step sizes, gamma 0.9, tau 0.02 (the seed's target step size),
# 4 sub-envs (cheaper collection per frame, still one update per frame).
#   python scripts/train_sac.py --config-name sac_fast run_dir=runs/sac_fast
defaults:
  - sac
  - _self_

run_dir: runs/sac_fast

train:
  total_frames: 20000
  eval_every: 1000
  eval_episodes: 20
  checkpoint_every: 5000

sac:
  actor_hidden: [64, 64]
  critic_hidden: [64, 64]
  actor_lr: 1.0e-3
  critic_lr: 1.0e-3
  alpha_lr: 1.0e-3
  gamma: 0.9
  tau: 0.02
  num_envs: 4
  frames_per_batch: 40
  init_random_frames: 1000
