# The learners of configs/default.yaml before its fast learner: a SAC of (128, 128) nets at
# lr 3e-4, gamma 0.99, tau 0.005, batches of 128 at 0.25 updates per frame, and PPO's step
# size 3e-3. The configs measured
# with them (compare, paper, sweep, hopper_flagship, smoke, teachers, teachers_hopper) list this
# file after `default`, so that their results stay theirs. Each field: docs/config.md.

sac:
  actor_hidden: [128, 128]
  critic_hidden: [128, 128]
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  alpha_lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  batch_size: 128
  utd_ratio: 0.25

ppo:
  lr: 3.0e-3
