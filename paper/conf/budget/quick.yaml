# @package _global_
# The quick profile's GP cost (paper/profiles/quick.yaml): refits every 2 iterations on at most
# 64 points with 3 optimiser steps, so that a smoke run of every method takes seconds. Set here and
# not as model.* overrides, which a method without a model (g, d, dpp, nn) would refuse: the method
# comes after the budget and clears the model.
model:
  fit_every: 2
  fit_points: 64
  fit_steps: 3
