# @package _global_
# Algorithm 1 as written: stepping stones wherever D++(n) beats D, not only near POIs
# (experiment=uniform_tight puts them near POIs, sec. 4.2).
reward:
  stones_near_pois: 0.0
