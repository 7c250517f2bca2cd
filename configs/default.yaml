# The main job (`make train`): PPO configurator over a shared SAC inner learner on
# configurable Reacher. About 7.5 minutes on 2 CPU cores; shows the configurator
# learning to move the target from an unreachable corner into the arm's reach.
# Every field is documented where its dataclass defines it (docs/config.md).
# Time units: inner frames (env steps of one sub-env), outer steps, outer iterations.

defaults:
  - _self_
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

run_dir: runs/bilevel       # tb/ (TensorBoard) and checkpoints/ go here
resume: null                # a run folder or checkpoint file to continue from
inner_init: null            # a scripts/train_sac.py checkpoint to warm-start the inner SAC
executor: serial            # serial (this process) | ray (one Ray actor per lane group)
device: auto                # CUDA when present

inner:
  kind: sac                 # sac | analytic | tabular (`inner=analytic` works too)
  lane_groups: 1            # G inner learners, each serving trainer.lanes / G lanes
  envs_per_lane: 1

ray:                        # used by executor=ray
  address: null             # null: a local Ray; auto or HOST:PORT: join a cluster
  num_cpus: 0               # CPUs of a local Ray (0: all)
  cpus_per_actor: 1
  threads_per_actor: 1      # torch threads inside each group's actor

reacher:
  sparse: false
  success_radius: 0.01
  bounds: 0.25
  config_noise: 0.0
  reward_dist_weight: 1.0
  reward_control_weight: 1.0
  max_episode_steps: 50

upper:
  max_shift: 0.05           # per component of (dx, dy)
  horizon: 4                # K outer steps per outer episode
  lambda_cost: 0.5          # C = lambda_cost * ||(dx, dy)||
  reset_mode: fixed
  start_target: [-0.2, -0.2]
  bounds: 0.25
  objective: cooperative    # or adversarial (R = -J - C)
  upper_discount: 0.9       # the seed's lambda (GAE's gamma)
  inner_frames: 250         # N inner frames per lane per inner phase
  features: [time]

ppo:
  hidden: [64, 64]
  lr: 3.0e-3
  gae_lambda: 0.95
  clip_epsilon: 0.2
  epochs: 5
  minibatch_size: 16
  entropy_coeff: 1.0e-3
  critic_coeff: 0.5
  max_grad_norm: 1.0
  normalize_advantage: true
  init_log_std: -0.5

sac:
  actor_hidden: [128, 128]
  critic_hidden: [128, 128]
  gamma: 0.99
  batch_size: 128
  init_random_frames: 1000
  frames_per_batch: 100
  utd_ratio: 0.5
  backend: fused
  num_threads: 1
  buffer_size: 200000

trainer:
  outer_iterations: 30
  lanes: 4
  eval_episodes: 2
  configurator: ppo         # ppo | fixed | random | grid_oracle
  reward_scale: 0.1
  oracle_grid: 0           # 0: spacing = upper.max_shift
  oracle_shifts: 3
  oracle_every: 3
  figure_every: 3
  seed: 0
  keep_checkpoints: 3
  progress: true
  tensorboard: true
  max_group_restarts: 3

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
