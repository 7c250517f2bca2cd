# @package _global_
# Where the teachers' runs start on Reacher (configs/teachers.yaml picks the file named as the
# env, so that another env keeps its own upper.start_config).
upper:
  start_config: [0.1, 0.1]  # the nominal target: fixed's, and where PPO's adversary starts
