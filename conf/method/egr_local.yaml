# @package _global_
# EGR, sparse GP, POI-relative features: the paper's rover-local setting (a GP per rover over its
# own state and the broadcast G) with the poi_relative features, under which z_-i and z_+n cross
# the coupling threshold: distance to the nearest POI in its radii, the rovers inside it over its
# coupling, inside or not.
defaults:
  - override /model: sparse
reward:
  kind: egr
  features:
    kind: poi_relative
