# The paper's first experiment (sec. 6.1): a 30 x 30 world, 10 rovers, 18 POIs placed at random
# with an observation radius drawn in [2, 5], coupling 3. The defaults of RoverEnvConfig and
# UniformLayoutConfig are this setup, so only the layout kind is named here.
layout:
  kind: uniform
