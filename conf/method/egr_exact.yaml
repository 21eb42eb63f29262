# @package _global_
# EGR, exact GP (the paper's model) over a bounded reservoir of points per agent.
defaults:
  - override /model: exact
reward:
  kind: egr
# A training run streams ~10^4 points per agent per iteration; an exact GP must keep a subset.
# A reservoir (a uniform sample of the whole history) keeps the std low wherever data ever
# arrived, which is what optimism needs; 200 points keep an iteration near 0.3 s on one core.
model:
  capacity: 200
  memory_policy: reservoir
