# @package _global_
# The round-2 uniform_tight world: perimeter starts, POIs at least 5 from the edge,
# the paper's radii U[2, 5]. It met "D++ >= 1.5x D" on its tuning seeds' mean (1.57) and failed on
# the reporting seeds (1.23 [0.98, 1.48]); with the margin adopted next (the lower end of the interval
# >= 1.5) it fails on the tuning seeds too (D++/D 1.56 [1.17, 2.11],
# paper/results/calibration/uniform_tight.csv). Kept so that round 2's results can be rerun.
defaults:
  - uniform_tight
env:
  layout:
    radius_range: [2.0, 5.0]
# the learned models' stepping stones only near POIs, by the sensor threshold uniform_tight set
# until 2026-12-20 (the search's rows ran with it)
reward:
  stones_near_pois: 1.3
