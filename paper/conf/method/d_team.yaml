# @package _global_
# D with a learned counterfactual: D_i = G(z) - G_hat(z_-i), G_hat(z_-i) from the additive team GP
# of egr_team_botorch (POI-relative local states, BoTorch's priors, fitted centrally), anchored at
# the observed G(z): G(z) - (G_hat(z) - G_hat(z_-i)). No stepping stones (no z_+n is asked): the
# team model's credit without its partner side, to compare with egr_team_botorch's.
defaults:
  - egr_team_botorch
reward:
  kind: d_team
