# @package _global_
# Method "EGR, sparse GP, POI-relative features, eq. 4" (issue 19, 1a): egr_local with both terms
# of each difference from the model (reward.estimated_g, as variant=eq4). The learned-credit
# search's selection for the rover-local family (tuning seeds 1000-1009 on the round-3 tight
# world, paper/results/search/uniform_tight.csv: candidate egr_local_eq4); a method of its own so that
# a sweep can compare it with the others in one multirun.
defaults:
  - egr_local
reward:
  estimated_g: true
