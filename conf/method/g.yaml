# @package _global_
# G: every rover learns from the system reward G(z). No learned model.
reward:
  kind: g
# the method comes after the experiment: this clears the GP settings an experiment sets
model: null
