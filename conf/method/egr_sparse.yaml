# @package _global_
# Method "EGR, sparse GP" (inducing points, streaming statistics): the affordable GP row.
defaults:
  - override /reward: egr
  - override /model: sparse
