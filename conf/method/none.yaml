# @package _global_
# No method preset: the reward and model groups as chosen.
