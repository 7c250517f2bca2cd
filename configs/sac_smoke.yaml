# Seconds-long smoke run of scripts/train_sac.py: tiny nets, a few hundred frames,
# one mid-run evaluation and checkpoint.
#   python scripts/train_sac.py --config-name sac_smoke run_dir=/tmp/sac_smoke
defaults:
  - sac
  - _self_

run_dir: runs/sac_smoke

env:
  target: [0.1, 0.1]

train:
  total_frames: 400
  eval_every: 200
  eval_episodes: 4
  log_every: 100
  checkpoint_every: 200
  progress: true

sac:
  actor_hidden: [32, 32]
  critic_hidden: [32, 32]
  batch_size: 64
  init_random_frames: 100
  frames_per_batch: 50
  eval_episodes: 4
