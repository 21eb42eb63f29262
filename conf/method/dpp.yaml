# @package _global_
# Method "dpp" for sweeps: `egr-train -m experiment=uniform method=g,d,dpp,nn,egr_sparse,egr_exact`.
defaults:
  - override /reward: dpp
