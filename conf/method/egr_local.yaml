# @package _global_
# Method "EGR, sparse GP, POI-relative features" (issue 19, 1a): the paper's rover-local setting
# (a GP per rover over its own state and the broadcast G) with the poi_relative features, under
# which z_-i and z_+n cross the coupling threshold: distance to the nearest POI in its radii,
# the rovers inside it over its coupling, inside or not.
defaults:
  - override /reward: egr
  - override /model: sparse
reward:
  features:
    kind: poi_relative
