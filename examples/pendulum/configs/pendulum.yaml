# The worked example of docs/extending.md: the bi-level loop on InvertedPendulum-v5 (pole
# mass and gravity, env/inverted_pendulum.yaml) with a configurator of one's own from a
# plugin module (examples/pendulum/direction_search.py). From the project's root:
#   python scripts/train_bilevel.py --config-dir examples/pendulum/configs --config-name pendulum
defaults:
  - default
  - override env: inverted_pendulum
  - _self_

run_dir: runs/pendulum
plugins: [examples.pendulum.direction_search]   # imported first, here and in every Ray actor

trainer:
  configurator: direction_search   # registered by the plugin; its keyword arguments:
                                   #   +trainer.configurator_args.sigma=0.3 on the command line
  lanes: 4
  outer_iterations: 6
  eval_episodes: 2
  warmup_frames: 250
  oracle_every: 5

upper:
  horizon: 3
  phase_frames: 100
