# @package _global_
# The paper's first experiment (sec. 6.1, Figs. 2a, 3, 4): a 30 x 30 world, 18 POIs and 10 rovers
# placed at random, observation radius drawn in [2, 5], coupling 3 everywhere (the defaults of
# env=uniform). Fig. 4's caption says "18 rovers and 10 POIs"; the text's numbers, used here, are
# 10 rovers and 18 POIs. The default experiment; choose the method with method=... (g, d, dpp,
# nn, egr_sparse, ...); fields only.
defaults:
  - override /env: uniform
env:
  # 30 moves of at most 1 unit: a rover can cross the world once, so teams must choose POIs
  episode_length: 30
reward:
  # G here is ~0.1-3 per step: the clip range [0.4, 1.2] is taken in units of the GP's reward
  # scale (the absolute floor alpha * 0.4 would swamp the signal; ablated in the reproduction)
  std_units: reward_scale
model:  # the GP methods' (a method without a model clears it)
  # refit after 5, 15, 35, 75, 155 iterations: hyperparameters follow the early data, and
  # refits (~1.5 s each on one core) stay a small part of the run
  fit_every: 5
  fit_growth: 2.0
trainer:
  iterations: 300
  checkpoint_every: 50
  progress: false
