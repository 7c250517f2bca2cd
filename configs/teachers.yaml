# The teachers' comparison on Reacher's targets (scripts/teachers_compare.py --env reacher):
# fixed (the nominal target), domain randomization, PLR, robust PLR, ACCEL and PPO under the
# adversarial objective, each a SAC learner trained from scratch on the same inner frames
# (trainer.lanes x outer_iterations x K x N = 4 x 16 x 4 x 250 = 64 000), then judged by
# scripts/robustness.py on a held-out 10 x 10 grid of targets. docs/teachers.md.
defaults:
  - default
  - former_learners         # the learners these results were measured with
  - _self_
  - optional teacher_start: ${env}   # the env's own start unless teacher_start/<env>.yaml

run_dir: runs/teachers/reacher

upper:
  phase_frames: 250         # N
  horizon: 4                # K
  lambda_cost: 1.0          # the adversary's change cost: small, so that it plays for J

trainer:
  lanes: 4
  outer_iterations: 16
  warmup_frames: 0          # the teachers alone decide where the learner trains
  final_evaluation: false   # a teacher has no shift policy; robustness.py judges every run
  oracle_every: 0           # no grid reference: the held-out grid is the measure
  figure_every: 0
  keep_checkpoints: 1
  progress: false

ppo:
  action: continuous  # the former default (this config's results)
