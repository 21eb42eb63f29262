# @package _global_
# D++ with the functional form (the paper's upper bound): Algorithm 1 on the true
# counterfactuals. No learned model.
reward:
  kind: dpp
# the method comes after the experiment: this clears the GP settings an experiment sets
model: null
