# The paper's first experiment (sec. 6.1): a 30 x 30 world, 10 rovers, 18 POIs placed at random
# with an observation radius drawn in [2, 5], coupling 3 (the RoverEnvConfig defaults). The layout
# fields are listed so that they can be overridden (env.layout.n_pois=...); see UniformLayoutConfig.
layout:
  kind: uniform
  n_pois: 18
  coupling: 3
  radius_range: [2.0, 5.0]
  value_range: [1.0, 1.0]
  margin: 0.0
