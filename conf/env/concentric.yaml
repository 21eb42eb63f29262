# The paper's second experiment (sec. 6.2): an inner ring of POIs worth 5 and an outer ring worth
# 15, coupling 3 everywhere, rovers starting at the centre (ConcentricLayoutConfig's defaults).
# The episode is short enough that only part of the POIs can be visited (experiment=concentric
# sets the paper's setup: 10 rovers, T = 12).
defaults:
  - layout: concentric
episode_length: 30
