# @package _global_
# The paper's third experiment (sec. 6.3, Fig. 8): the uniform world with coupling c swept over
# 2 .. 9 (`env.layout.coupling=2,3,4,5,6,7,8,9` in a multirun) and the number of POIs scaled down
# as ceil(18 / c) (9, 6, 5, 4, 3, 3, 3, 2) so that the 10 rovers, at most floor(10 / c) teams at
# a time, have the time to reach them. The paper gives neither the counts nor the rule; this is ours.
defaults:
  - uniform
env:
  layout:
    n_pois: ${egr_ceil_div:18,${env.layout.coupling}}
trainer:
  iterations: 150
