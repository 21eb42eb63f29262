# @package _global_
# The round-3 uniform_tight world: perimeter starts, POIs at least 5 from the edge,
# POI radii U[1.5, 3.5]. It passed the margin criterion on the tuning seeds 1000-1009 (D++/D 2.10
# [1.53, 3.02], D++/G 3.32 [2.22, 5.40]) and failed it on the reporting seeds 0-9 (D++/D 1.64
# [1.19, 2.43]; paper/results/calibration/uniform_tight.csv). The learned-credit search
# (python -m paper.credit_search, paper/results/search/uniform_tight.csv) ran on this world,
# before round 4 replaced it. Kept so that those rows can be rerun and extended.
defaults:
  - uniform_tight
env:
  layout:
    radius_range: [1.5, 3.5]
# the learned models' stepping stones only near POIs, by the sensor threshold uniform_tight set
# until 2026-12-20 (the search's rows ran with it)
reward:
  stones_near_pois: 1.3
