# @package _global_
# The team selection (egr_team_botorch: the additive team GP over POI-relative local states,
# BoTorch's priors, anchored) with stepping stones only within k observation radii of a POI
# (reward.stones_within_radii), the rule the partner-side search picked (paper/README.md, "The
# partner side": the radii candidate its selection rule ranks first in the team family). Stated in
# each POI's own radius, so one k serves every world and coupling of the paper profile.
defaults:
  - egr_team_botorch
reward:
  stones_near_pois: 0.0
  stones_within_radii: 1.0
