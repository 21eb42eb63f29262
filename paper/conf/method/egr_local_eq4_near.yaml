# @package _global_
# The rover-local selection (egr_local_eq4: a sparse GP per rover over POI-relative features,
# eq. 4) with stepping stones only within k observation radii of a POI, the k of egr_team_near
# (one rule for every learned row; paper/README.md, "The partner side").
defaults:
  - egr_local_eq4
reward:
  stones_near_pois: 0.0
  stones_within_radii: 1.0
