# The paper's first experiment (sec. 6.1): a 30 x 30 world, 10 rovers, 18 POIs placed at random
# with an observation radius drawn in [2, 5], coupling 3: the defaults of RoverEnvConfig and of the
# uniform layout (egr_gp.domain.layouts.UniformLayoutConfig; override as env.layout.n_pois=...).
defaults:
  - layout: uniform
