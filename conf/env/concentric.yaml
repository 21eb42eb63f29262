# The paper's second experiment (sec. 6.2): an inner ring of POIs worth 5 and an outer ring worth
# 15, coupling 3 everywhere, rovers starting at the centre. The episode is short enough that only
# part of the POIs can be visited (the reproduction issue tunes it to about 40 %).
# Fields as in ConcentricLayoutConfig, listed so that they can be overridden.
episode_length: 30
layout:
  kind: concentric
  n_inner: 6
  n_outer: 6
  inner_ring_radius: 6.0
  outer_ring_radius: 13.0
  inner_value: 5.0
  outer_value: 15.0
  inner_coupling: 3
  outer_coupling: 3
  obs_radius: 3.0
  start_spread: 1.0
