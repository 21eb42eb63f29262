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
# The table below is the candidate "two teams" (2026-12-15, from the screening rows): from
# coupling 5 on, 2c + 2 rovers and 2 POIs (room for two teams, with two rovers to spare) and 300
# iterations; couplings 2-4 keep 10 rovers and ceil(18 / c) POIs, with 300 iterations. It is
# judged coupling by coupling on tuning seeds 1000-1009 (`calibrate_coupling --coupling <c>
# --name two_teams`); until every coupling has a passing row it is a candidate, not a
# calibrated world (REPRODUCTION.md, "Calibrating the coupling sweep").
defaults:
  - uniform
env:
  episode_length: "${egr_by_coupling:${env.layout.coupling},{2: 30, 3: 30, 4: 30, 5: 30, 6: 30, 7: 30, 8: 30, 9: 30}}"
  n_rovers: "${egr_by_coupling:${env.layout.coupling},{2: 10, 3: 10, 4: 10, 5: 12, 6: 14, 7: 16, 8: 18, 9: 20}}"
  layout:
    n_pois: "${egr_by_coupling:${env.layout.coupling},{2: 9, 3: 6, 4: 5, 5: 2, 6: 2, 7: 2, 8: 2, 9: 2}}"
trainer:
  iterations: "${egr_by_coupling:${env.layout.coupling},{2: 300, 3: 300, 4: 300, 5: 300, 6: 300, 7: 300, 8: 300, 9: 300}}"
