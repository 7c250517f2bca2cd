# SAC (+ optional HuRL) on ConfigurableReacher: `python scripts/train_sac.py`.
# Override any field on the command line, e.g.
#   python scripts/train_sac.py env.sparse=true sac.hurl.enabled=true sac.hurl.heuristic=distance
# All time fields are in inner frames (env steps of one sub-env).

defaults:
  - _self_
  - env: reacher_target        # or hopper_physics, halfcheetah_friction (configs/env/)
  - override hydra/job_logging: none    # the console says it all; no log file before the
  - override hydra/hydra_logging: none  #   run folder is claimed

run_dir: runs/sac              # TensorBoard events, checkpoints and the final evaluation
overwrite: false               # true: clear a run_dir that holds another run

env:
  id: null                     # null: ConfigurableReacher; else a gymnasium id, e.g. Hopper-v5
  sparse: false                # Reacher: seed 001's sparse reward (0 within success_radius, else -1)
  success_radius: 0.01         # Reacher: m, success criterion (and the sparse reward's radius)
  target: null                 # Reacher: null = Reacher-v5's random target at every reset; [x, y]: fixed
  max_episode_steps: null      # null: the env's own time limit (Reacher 50, Hopper-v5 1000)
  space: null                  # a gymnasium env's configuration space (env=hopper_physics sets it)
  config: null                 # with space: the fixed configuration to train at; null: nominal

train:
  total_frames: 30000          # inner frames of the run
  eval_every: 5000             # frames between deterministic evaluations
  eval_episodes: 20
  log_every: 1000              # frames between train/ and time/ scalars
  checkpoint_every: 10000      # frames between checkpoints (ckpt.pt, atomic); 0: only at the end
  save_buffer: false           # include the replay buffer in checkpoints (large)
  policy_every: 0              # frames between saved policy snapshots (policies/), for collect_offline
  resume: null                 # path of a checkpoint to resume from; "auto": run_dir/ckpt.pt if present
  bc_path: null                # offline data (collect_offline.py) for a BC warm start of the actor
  bc_epochs: 10
  progress: true               # tqdm progress bar

sac:
  seed: 0
  device: cpu                  # cpu, cuda, cuda:N or auto (CUDA when present)
  num_envs: 1
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]
  activation: relu
  gamma: 0.99
  tau: 0.005
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  alpha_lr: 3.0e-4
  alpha_init: 1.0
  fixed_alpha: false
  target_entropy: auto
  loss_function: l2
  batch_size: 256
  buffer_size: 1000000
  init_random_frames: 100
  frames_per_batch: 50
  utd_ratio: 1.0
  updates_per_batch: null      # null: utd_ratio per frame; N: N updates after each collector batch
  backend: fused               # fused (fast) or torchrl (SACLoss reference)
  eval_episodes: 10
  num_threads: 1               # 1 is fastest on a shared 2-core CPU; 0 keeps torch's default
  nonfinite: raise
  hurl:
    enabled: false
    heuristic: zero            # zero, distance, mc, prev_critic
    lam0: 0.9
    schedule: constant         # constant, tanh, linear, exp
    alpha: 1.0
    num_iters: 100
    iter_frames: 1000
    tanh_constant: arctanh
    reset_on_configure: true
    distance_scale: 100.0
    mc_path: null
    mc_hidden: [256, 256]
    mc_activation: relu
    mc_epochs: 30
    mc_lr: 1.0e-3
    mc_batch_size: 128

hydra:
  run:
    dir: .                     # the script claims run_dir itself: a failed start writes nothing
  output_subdir: null
  job:
    chdir: false
