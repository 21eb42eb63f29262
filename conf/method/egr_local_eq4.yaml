# @package _global_
# EGR, sparse GP, POI-relative features, eq. 4: egr_local with both terms of each difference from
# the model (reward.estimated_g). The learned-credit search's selection for the rover-local
# family (paper/README.md, "The learned-credit search"); a method of its own so that a sweep can
# compare it with the others in one multirun.
defaults:
  - egr_local
reward:
  estimated_g: true
