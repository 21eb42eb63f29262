# @package _global_
# D: the difference reward D_i = G(z) - G(z_{-i}) (paper eq. 1), with the functional form.
# No learned model.
reward:
  kind: d
# the method comes after the experiment: this clears the GP settings an experiment sets
model: null
