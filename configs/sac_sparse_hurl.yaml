# Sparse Reacher (seed 001) with HuRL and the distance heuristic h = r - 100 d,
# gamma 0.9 and lam0 0.5 as in the seed's Table 2 (constant lam: its alpha = 1e5).
#   python scripts/train_sac.py --config-name sac_sparse_hurl run_dir=runs/sparse_hurl
#   python scripts/train_sac.py --config-name sac_sparse_hurl sac.hurl.enabled=false  # plain SAC
defaults:
  - sac_fast
  - _self_

run_dir: runs/sac_sparse_hurl

env:
  sparse: true

train:
  total_frames: 10000
  eval_every: 2000
  eval_episodes: 50

sac:
  gamma: 0.9
  hurl:
    enabled: true
    heuristic: distance
    lam0: 0.5
    schedule: constant
