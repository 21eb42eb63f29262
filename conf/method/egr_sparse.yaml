# @package _global_
# EGR, sparse GP (inducing points, streaming statistics): Algorithm 1 on a GP per rover, optimism
# alpha * clip(std, 0.4, 1.2) (RewardConfig's defaults). The affordable GP row, and the default.
defaults:
  - override /model: sparse
reward:
  kind: egr
