# @package _global_
# Method "d" for sweeps: `egr-train -m experiment=uniform method=g,d,dpp,nn,egr_sparse,egr_exact`.
defaults:
  - override /reward: d
