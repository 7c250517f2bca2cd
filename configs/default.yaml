# The main job (`make train`): PPO configurator over a shared SAC inner learner on
# configurable Reacher, the target starting in an unreachable corner; at lambda_cost = 25 the
# grid oracle moves it into the arm's reach and stops there. PPO picks each shift from the
# oracle's 9 grid moves at lr 1e-3; 8 lanes, N = 100, 41 outer iterations after a warm-up of the
# learner on uniform targets; the learner is configs/sac_fast.yaml's SAC, (64, 64) nets on
# batches of 256 at 0.125 updates per frame; the run ends with the final evaluation (S of PPO's
# most probable moves against the grid oracle on the final learner). Measured S and wall times over seeds 0-9:
# docs/benchmarks.md, "The bi-level main job" (scripts/main_job_seeds.py). The configs that inherit this one (compare, paper, sweep,
# hopper_flagship, smoke, teachers) pin the former values they were measured with, and take
# the learners of before the fast one from configs/former_learners.yaml.
# Every field is documented where its dataclass defines it (docs/config.md).
# Time units: inner frames (env steps of one sub-env), outer steps, outer iterations.

defaults:
  - _self_
  - env: reacher_target      # the lower level's env: reacher_target, hopper_physics, halfcheetah_friction
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

run_dir: runs/bilevel       # tb/ (TensorBoard) and checkpoints/ go here; unless named on the
                            #   command line, the first free of runs/bilevel, runs/bilevel_1, ...
overwrite: false            # true: clear a run_dir that holds another run
resume: null                # a run folder or checkpoint file to continue from
inner_init: null            # a scripts/train_sac.py checkpoint to warm-start the inner SAC
executor: serial            # serial (this process) | ray (one Ray actor per lane group)
plugins: []                 # modules of your own code, imported first (docs/extending.md)
device: auto                # CUDA when present

inner:
  kind: sac                 # sac | analytic | tabular (`inner=analytic` works too)
  lane_groups: 1            # G inner learners, each serving trainer.lanes / G lanes
  envs_per_lane: 1

inner_sharing: null         # older key, still read: shared = inner.lane_groups=1, per_lane = lanes
envs_per_lane: null         # older key, still read: inner.envs_per_lane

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
  num_envs: 1               # set by the factory (trainer.lanes x inner.envs_per_lane)
  device: cpu               # set by the factory (device)

upper:
  # The change cost is sized against J (docs/bilevel.md, "The change cost"). J is a 50-frame
  # return of -distance: it spanned about 13 over the grid in the measured SAC runs, 10.7 on
  # the exact stand-in (envs.standins.reacher_episode_lane), where entering the arm's reach
  # from the start gains 3.2 and 2.7 per diagonal shift and moves inside it 0.5 and 0.4.
  # A diagonal shift of max_shift costs lambda_cost * 0.0707: 1.77 at 25 (0.035 at the old
  # 0.5, which never changed the oracle's choice). On the stand-in the grid oracle moves as if
  # shifts were free for lambda_cost below about 5, moves twice into the reach and stops
  # between about 14 and 37, and never moves above about 154; 25 sits inside the middle band.
  max_shift: 0.05           # per component of (dx, dy); = the oracle grid's spacing (11 x 11)
  horizon: 4                # K outer steps per outer episode
  lambda_cost: 25.0         # C = lambda_cost * ||(dx, dy)||
  reset_mode: fixed
  start_config: [-0.2, -0.2]
  bounds: 0.25
  objective: cooperative    # or adversarial (R = -J - C)
  upper_discount: 0.9       # the seed's lambda (GAE's gamma)
  phase_frames: 100         # N inner frames per lane per inner phase
  features: [time]          # time, return, frames_trained (the learner's frames so far)
  j_estimator: undiscounted # or discounted: sum_t sac.gamma^t r_t (seed 000's mu0^T V)
  inner_reset: none         # or per_episode: each outer episode starts from the built learner
  low: null                 # a d-dimensional box [low, high] (inner.kind=analytic for now);
  high: null                #   null: Reacher's target box [-bounds, bounds]^2
  cost_weights: null        # per-dimension w of lambda_cost * ||w * delta||; null: w = 1
  start_target: null        # former name of start_config, still read (with a warning)
  inner_frames: null        # former name of phase_frames, still read (with a warning)

ppo:
  hidden: [64, 64]
  lr: 1.0e-3                # 3e-3 collapsed the grid head's moves within ~10 updates
  gae_lambda: 0.95
  clip_epsilon: 0.2
  epochs: 5
  minibatch_size: 16
  entropy_coeff: 1.0e-3
  critic_coeff: 0.5
  max_grad_norm: 1.0
  normalize_advantage: true
  init_log_std: -1.0        # PPO's exploration noise (pre-tanh); -0.5 explored longer
  final_log_std: null       # an exploration schedule: the log std capped, linearly from
  anneal_updates: 0         #   init_log_std to final_log_std over anneal_updates updates
  action: grid              # a categorical over the moves {-max_shift, 0, max_shift}^d; or
                            #   continuous: a TanhNormal (init_log_std, the schedule, state_std)
  grid_stay_prob: null      # grid: the initial probability of staying put (null: ~uniform)
  state_std: false          # true: the log std a second head of the MLP (per outer step)

teacher:                    # trainer.configurator: domain_randomization | plr | robust_plr | accel
  capacity: 64              # the level buffer's configurations
  replay_prob: 0.5          # p: replay from the buffer (once min_fill full), else new ones
  temperature: 0.1          # beta of the rank prioritization
  staleness_coef: 0.1       # rho: (1 - rho) P_S + rho P_C
  min_fill: 0.5             # share of capacity before replay starts
  score: positive_value_loss  # or max_mc, learnability (success-rate tasks: sparse Reacher)
  edit_shift: null          # ACCEL's edit size per dimension (null: upper.max_shift)
  dr_low: null              # DR's (and new configurations') uniform distribution [dr_low,
  dr_high: null             #   dr_high]; null: the box

sac:
  actor_hidden: [64, 64]    # configs/sac_fast.yaml's learner: an update's cost on this CPU is
  critic_hidden: [64, 64]   #   mostly fixed overhead, so half the updates on batches twice as
  gamma: 0.9                #   large (utd 0.125 x 256 against 0.25 x 128) take half the time
  batch_size: 256
  init_random_frames: 1000
  frames_per_batch: 100
  utd_ratio: 0.125          # SAC updates per inner frame (0.5: a quarter of the frames per second)
  backend: fused
  num_threads: 1
  buffer_size: 200000
  seed: 0  # set by the factory in a bi-level run
  device: cpu  # set by the factory in a bi-level run
  num_envs: 1  # set by the factory in a bi-level run
  activation: relu
  tau: 0.02
  actor_lr: 0.001
  critic_lr: 0.001
  alpha_lr: 0.001
  alpha_init: 1.0
  fixed_alpha: false
  target_entropy: auto
  loss_function: l2
  updates_per_batch: null
  eval_episodes: 10
  nonfinite: raise
  hurl:                     # heuristic-guided RL of the inner learner (docs/inner.md)
    enabled: false
    heuristic: zero
    lam0: 0.9
    schedule: constant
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
    mc_lr: 0.001
    mc_batch_size: 128

trainer:
  outer_iterations: 41      # 31 before: S still rose over the last ten (docs/benchmarks.md, levers)
  lanes: 8
  eval_episodes: 2
  configurator: ppo         # ppo | fixed | random | grid_oracle
  configurator_args: {}     # keyword arguments of a user's configurator (docs/extending.md)
  reward_scale: 0.1
  oracle_grid: 0           # 0: spacing = upper.max_shift
  oracle_shifts: 3
  oracle_every: 10          # references before iterations 1, 11, ..., 41 (the last)
  reference_episodes: 0     # episodes behind each grid point's J (0: eval_episodes)
  reference_phase_frames: 0 # > 0: J after an inner phase of this many frames (adapting episodes)
  figure_every: 3
  seed: 0
  keep_checkpoints: 3
  progress: true
  tensorboard: true
  max_group_restarts: 3
  warmup_frames: 1250       # inner frames per lane at uniform configurations before iteration 1
  final_evaluation: true    # S of the mean policy on the final learner, after the last iteration

hydra:
  run:
    dir: .
  sweep:                    # -m: each job runs in <run_dir>/<job number>_<its overrides>;
    dir: ${run_dir}         #   the sweep's multirun.yaml goes to <run_dir>
    subdir: .
  output_subdir: null
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [run_dir, resume, overwrite, inner_init, trainer.progress]
