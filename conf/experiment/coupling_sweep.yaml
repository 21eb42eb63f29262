# @package _global_
# The paper's third experiment (sec. 6.3, Fig. 8): the uniform world with coupling c swept over
# 2 .. 9 (`env.layout.coupling=2,3,4,5,6,7,8,9` in a multirun). The paper scales the POIs down
# "to make sure agents have sufficient time to explore and coordinate" and gives neither the
# counts nor the rule. Each coupling's world (episode length, POIs, rovers, iterations) is one
# entry of the tables below, read through ${egr_by_coupling:${env.layout.coupling},{c: value}}
# (egr_gp.training.config), so the sweep's key stays env.layout.coupling.
#
# Round 2's world (all couplings): T = 30, ceil(18 / c) POIs (9, 6, 5, 4, 3, 3, 3, 2), 10
# rovers, 150 iterations. There D++ with the functional form, the upper bound, scored 0.1-0.3
# from coupling 6: the sweep could not test the paper's claim there (issue 18).
# Since issue 18 each coupling's world is calibrated on tuning seeds 1000-1009 before any EGR run
# on it (python -m egr_gp.report.calibrate_coupling; criteria in egr_gp/training/calibration.py:
# the lower end of the 95 % interval of D++'s final POIs per episode >= 1, and from coupling 3
# D++ / D's lower end >= 1.5); every candidate's row: results/calibration/coupling_sweep.csv.
defaults:
  - uniform
env:
  episode_length: "${egr_by_coupling:${env.layout.coupling},{2: 30, 3: 30, 4: 30, 5: 30, 6: 30, 7: 30, 8: 30, 9: 30}}"
  n_rovers: "${egr_by_coupling:${env.layout.coupling},{2: 10, 3: 10, 4: 10, 5: 10, 6: 10, 7: 10, 8: 10, 9: 10}}"
  layout:
    n_pois: "${egr_by_coupling:${env.layout.coupling},{2: 9, 3: 6, 4: 5, 5: 4, 6: 3, 7: 3, 8: 3, 9: 2}}"
trainer:
  iterations: "${egr_by_coupling:${env.layout.coupling},{2: 150, 3: 150, 4: 150, 5: 150, 6: 150, 7: 150, 8: 150, 9: 150}}"
