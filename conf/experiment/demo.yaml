# @package _global_
# `make demo`: EGR (method=egr_sparse, the default) on a small uniform world, about 20 s of
# training on 2 cores. Sets fields only, so `experiment=demo method=dpp` etc. compose.
env:
  n_rovers: 6
  episode_length: 30
  layout:
    n_pois: 6
    coupling: 2
    radius_range: [3.0, 5.0]
reward:
  # rewards here are small (G ~ 0.1-1.5), so the clip range [0.4, 1.2] is taken in units of the
  # reward scale; in absolute units the floor alpha * 0.4 swamps the signal (the run climbs, then
  # drifts back once the optimistic bonus dominates).
  std_units: reward_scale
trainer:
  iterations: 150
  checkpoint_every: 25
