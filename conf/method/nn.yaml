# @package _global_
# Method "nn" for sweeps: `egr-train -m experiment=uniform method=g,d,dpp,nn,egr_sparse,egr_exact`.
defaults:
  - override /reward: nn
