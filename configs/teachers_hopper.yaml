# The teachers' comparison on Hopper's physics (scripts/teachers_compare.py --env hopper):
# torso mass in [1.5, 7.5] kg and floor friction in [0.3, 2.0] (configs/env/hopper_physics.yaml,
# episodes of 200 frames), the same six methods as configs/teachers.yaml, each a SAC learner
# trained from scratch on 4 x 10 x 4 x 500 = 80 000 inner frames, judged on a held-out
# 10 x 10 grid of physics (RRLS's grid size). docs/teachers.md.
defaults:
  - default
  - former_learners         # the learners these results were measured with
  - override env: hopper_physics
  - _self_

run_dir: runs/teachers/hopper

upper:
  start_config: [3.5, 0.98]  # the grid point next to Hopper's own physics (3.665 kg, 0.9-1.0)
  phase_frames: 500          # N
  horizon: 4                 # K
  lambda_cost: 1.0           # the adversary's change cost: small against J (hundreds)

trainer:
  lanes: 4
  outer_iterations: 10
  reward_scale: 0.01         # PPO's adversary: J ~ hundreds per 200-frame episode
  warmup_frames: 0
  final_evaluation: false
  oracle_every: 0
  figure_every: 0
  keep_checkpoints: 1
  progress: false

ppo:
  action: continuous  # the former default (this config's results)
