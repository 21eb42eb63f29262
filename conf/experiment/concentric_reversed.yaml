# @package _global_
# Fig. 6's variant of the concentric experiment: the inner ring is the valuable one (15) and the
# outer ring worth 5. Scripted inner sweeps score G = 90, outward teams G = 15: EGR should explore
# the outer ring (its std is high there) and come back to the inner ring.
defaults:
  - concentric
env:
  layout:
    inner_value: 15.0
    outer_value: 5.0
