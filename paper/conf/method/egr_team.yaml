# @package _global_
# Method "EGR, team GP" (issue 19, 1b): one additive team GP of G over the rovers' POI-relative
# local states (distance to the nearest POI in its radii, the rovers inside it over its coupling,
# inside or not), fitted centrally and used by every rover. Report it as a team model (it sees
# every rover's state), not as the paper's rover-local setting. No posterior maps are saved
# during training (the trainer saves them for per-rover GPs); egr_gp.training.analysis
# .posterior_maps draws the team model's f and its std from a checkpointed model.
defaults:
  - override /reward: egr_team
  - override /model: team
reward:
  features:
    kind: poi_relative
