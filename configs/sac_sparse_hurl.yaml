# Sparse Reacher (seed 001) with HuRL and the distance heuristic h = r - 100 d, gamma 0.9
# and a constant lam = 0.5, on the fast dense-Reacher settings (configs/sac_fast.yaml):
# 50-step episodes, (64, 64) relu nets, step sizes 1e-3, minibatch 256, one update per
# frame, 10k frames. It takes only gamma, lam0 and the heuristic from the seed's Table 2;
# every other setting differs. Seed 001's Table 2 itself is configs/hurl_sparse_reacher.yaml.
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
