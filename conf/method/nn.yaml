# @package _global_
# The neural-network approximation baseline through Algorithm 1 (mean only: no optimism). Its
# network is configured under reward.neural (hidden, layers, lr, ...), not by the model group.
reward:
  kind: nn
# the method comes after the experiment: this clears the GP settings an experiment sets
model: null
