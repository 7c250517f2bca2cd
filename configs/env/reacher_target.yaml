# @package _global_
# The flagship: ConfigurableReacher, whose target (x, y) is the configuration (the reacher
# section sets the env, the upper section the box [-bounds, bounds]^2 and the shifts).
#   python scripts/train_bilevel.py env=reacher_target    # the default
env:
  id: null
  space: null
  config: null
  # sparse, success_radius, target: scripts/train_sac.py's Reacher only (env.id null)
  sparse: false
  success_radius: 0.01
  target: null
  max_episode_steps: null
