# @package _global_
# No optimism: Algorithm 1 on the posterior mean alone (alpha = 0 instead of 1).
reward:
  alpha: 0.0
