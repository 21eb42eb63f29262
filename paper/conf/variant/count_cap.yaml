# @package _global_
# Bounded counts: the count feature folds every count above 3 (the coupling of the uniform worlds)
# onto 3, so z_+n never queries counts the data cannot reach.
reward:
  features:
    count_cap: 3
