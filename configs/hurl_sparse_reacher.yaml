# Seed 001's sparse-Reacher experiment, Table 2, setting by setting (tests/test_hurl_faithful.py
# checks each one):
#   python scripts/train_sac.py --config-name hurl_sparse_reacher run_dir=runs/hurl_sparse
#   python scripts/train_sac.py --config-name hurl_sparse_reacher sac.hurl.enabled=false  # SAC
#   python scripts/hurl_sparse_experiment.py      # SAC against HuRL over seeds (docs/inner.md)
#
# An *iteration* is the seed's (its SAC is Garage's): collect one batch of 10 000 frames with
# the current policy, then 1024 gradient steps on minibatches of 128 from the replay buffer,
# then evaluate the deterministic mean policy on 10 rollouts (undiscounted return and success
# rate), and move lam. The train.* frame counts below are multiples of that batch.
#
# Table 2                              here
#   Sparse-Reacher-v2, obs dim 11        ConfigurableReacher (Reacher-v5, obs dim 10: v5 drops
#                                        the z of fingertip - target, which is always 0), sparse
#   evaluation horizon 500               env.max_episode_steps 500
#   gamma 0.9                            sac.gamma
#   batch size 10000                     sac.frames_per_batch (frames per iteration)
#   policy NN (64, 64), value (256, 256), tanh    sac.actor_hidden, critic_hidden, activation
#   policy / value step size 2.5e-4      sac.actor_lr, critic_lr (alpha_lr too: Garage's SAC
#                                        steps the temperature with the policy step size)
#   target step size 0.02                sac.tau
#   minibatch size 128                   sac.batch_size
#   grad steps per iteration 1024        sac.updates_per_batch
#   HuRL lam0 0.5, alpha 1e5             sac.hurl.lam0, alpha (tanh schedule: lam ~ lam0 throughout)
#   h(s) = r(s) - 100 ||e(s) - g(s)||    sac.hurl.heuristic distance, distance_scale 100
# Not in the table, from Garage's SAC that the seed ran: no uniform-random warm-up (the first
# iteration is collected by the initial policy, init_random_frames 0), temperature tuned to
# -dim(A) from alpha 1, replay capacity 1e6.
defaults:
  - sac
  - _self_

run_dir: runs/hurl_sparse_reacher

env:
  sparse: true
  success_radius: 0.01
  target: null                 # Reacher's random target at every reset, as in Reacher-v2
  max_episode_steps: 500

train:
  total_frames: 500000         # 50 iterations (the HuRL code's default n_epochs at batch 10000)
  eval_every: 10000            # after every iteration
  eval_episodes: 10            # 10 rollouts of the deterministic mean policy
  log_every: 10000             # one train() call = one iteration
  checkpoint_every: 10000

sac:
  actor_hidden: [64, 64]
  critic_hidden: [256, 256]
  activation: tanh
  gamma: 0.9
  tau: 0.02
  actor_lr: 2.5e-4
  critic_lr: 2.5e-4
  alpha_lr: 2.5e-4
  batch_size: 128
  buffer_size: 1000000
  init_random_frames: 0
  num_envs: 20                 # each sub-env runs one whole 500-step episode per iteration
  frames_per_batch: 10000
  updates_per_batch: 1024
  eval_episodes: 10
  hurl:
    enabled: true
    heuristic: distance
    distance_scale: 100.0
    lam0: 0.5
    schedule: tanh
    alpha: 1.0e5
    num_iters: 50              # N of the schedule: train.total_frames / iter_frames
    iter_frames: 10000         # one schedule iteration = one collector batch
    reset_on_configure: true
