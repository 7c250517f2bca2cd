# Seed 001's dense experiment on Hopper (Table 3, its Hopper-v2 column, on Hopper-v5):
#   python scripts/train_sac.py --config-name hurl_dense_hopper run_dir=runs/hopper   # SAC
#   python scripts/hurl_dense_pipeline.py        # the whole pipeline (docs/inner.md)
#
# An iteration: one batch of 4000 frames with the current policy, then 1024 gradient steps
# on minibatches of 128, then 10 deterministic rollouts. The methods of the comparison
# (BC, SAC, SAC w/ BC, HuRL-zero, HuRL-MC) differ only in the BC warm start and
# sac.hurl (scripts/hurl_dense_pipeline.py sets those, from Table 3).
#
# Table 3 (Hopper)                     here
#   obs dim 11, action dim 3             Hopper-v5 (the same)
#   evaluation horizon 1000              Hopper-v5's time limit (env.max_episode_steps null)
#   gamma 0.999                          sac.gamma
#   batch size 4000                      sac.frames_per_batch
#   policy (64, 64), value (256, 256), tanh     sac.actor_hidden, critic_hidden, activation
#   policy step size 2.5e-4              sac.actor_lr (and alpha_lr, as Garage's SAC)
#   value step size 5e-4                 sac.critic_lr
#   target step size 0.02                sac.tau
#   minibatch 128, 1024 grad steps/iter  sac.batch_size, sac.updates_per_batch
#   MC heuristic (256, 256), Adam 1e-3, minibatch 128, 30 epochs   sac.hurl.mc_*
defaults:
  - sac
  - _self_

run_dir: runs/hurl_dense_hopper

env:
  id: Hopper-v5

train:
  total_frames: 800000         # 200 iterations of 4000 (the seed's behaviour run; it gives no length for the compared runs)
  eval_every: 4000
  eval_episodes: 10
  log_every: 4000
  checkpoint_every: 40000
  bc_epochs: 30                # the HuRL code's w_n_epoch for Hopper

sac:
  actor_hidden: [64, 64]
  critic_hidden: [256, 256]
  activation: tanh
  gamma: 0.999
  tau: 0.02
  actor_lr: 2.5e-4
  critic_lr: 5.0e-4
  alpha_lr: 2.5e-4
  batch_size: 128
  buffer_size: 1000000
  init_random_frames: 0
  num_envs: 4
  frames_per_batch: 4000
  updates_per_batch: 1024
  eval_episodes: 10
  hurl:
    enabled: false
    schedule: tanh
    iter_frames: 4000
    num_iters: 200
    mc_hidden: [256, 256]
    mc_activation: tanh
    mc_epochs: 30
    mc_lr: 1.0e-3
    mc_batch_size: 128
