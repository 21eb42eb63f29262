# The paper's second experiment (sec. 6.2): an inner ring of POIs worth 5 and an outer ring worth
# 15, coupling 3 everywhere, rovers starting at the centre. The episode is short enough that only
# part of the POIs can be visited (the reproduction issue tunes it to about 40 %).
episode_length: 30
layout:
  kind: concentric
