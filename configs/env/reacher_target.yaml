# @package _global_
# The flagship: ConfigurableReacher, whose target (x, y) is the configuration (the reacher
# section sets the env, the upper section the box [-bounds, bounds]^2 and the shifts).
#   python scripts/train_bilevel.py env=reacher_target    # the default
env:
  id: null
  space: null
  config: null
