# The second flagship (scripts/physics_experiment.py): PPO configures Hopper-v5's torso mass
# and floor friction (configs/env/hopper_physics.yaml: a 7 x 6 grid of physics, shifts of
# 1 kg and 0.34 friction, episodes of 200 frames) for a SAC agent pretrained at the start
# physics (3.5 kg, 0.98), under the cooperative objective (the physics where the agent does
# best, net of the cost) and the adversarial one (where it fails, as RARL), beside the grid
# oracle (exact bi-level VI on the grid: under the adversarial objective, the grid search's
# worst case). Stationary upper MDP and N = 0: the agent is the pretrained one in every
# outer step, so J is a fixed function of the physics and the grid oracle is exact up to
# J's evaluation noise. With N > 0 the agent adapts to each physics first: the variant whose
# command heads the table `hopper_physics_adapt` of docs/bilevel.md (TABLES in
# bilevel_torchrl/experiments/report.py).
defaults:
  - default
  - former_learners         # the learners these results were measured with
  - override env: hopper_physics
  - _self_

run_dir: runs/hopper_flagship

upper:
  horizon: 3                # K
  phase_frames: 0           # N: the pretrained agent as it is (200: an episode's worth of adaptation)
  lambda_cost: 25.0         # a mass or friction step costs 25 * 0.34 = 8.5 (J: a 200-frame return)
  inner_reset: per_episode  # J depends on the physics sequence only (seed 000's stationary case)
  features: [time]

sac:
  init_random_frames: 0     # warm-started by inner_init
  utd_ratio: 0.5

trainer:
  final_evaluation: false  # the former default (this config's results)
  warmup_frames: 0  # the former default (this config's results)
  outer_iterations: 81
  lanes: 4
  reward_scale: 0.01        # R ~ 1300 per episode: PPO's critic learns values of about 13
  eval_episodes: 2
  reference_episodes: 4     # per grid point (42 points)
  oracle_every: 20          # references before iterations 1, 21, 41, 61 and 81 (the last one)
  figure_every: 20
  keep_checkpoints: 1
  progress: false

ppo:
  init_log_std: -0.5  # the former default (this config's results)
  action: continuous  # the former default (this config's results)
