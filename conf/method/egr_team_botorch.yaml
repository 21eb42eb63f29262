# @package _global_
# EGR, team GP, BoTorch's priors: one additive team GP of G over the rovers' POI-relative local
# states (distance to the nearest POI in its radii, the rovers inside it over its coupling, inside
# or not), fitted centrally on a reservoir of steps and used by every rover: G_hat(z_-i) drops the
# rover's term and recounts its neighbours, z_+n adds n terms at its place; anchored at the
# observed G(z) (reward.anchored). BoTorch's default hyperparameter priors (model.priors=botorch:
# the dimension-scaled LogNormal on the lengthscales, egr_gp/models/priors.py). Report it as a team
# model (it sees every rover's state), not as the paper's rover-local setting. The learned-credit
# search's team selection (paper/README.md, "The learned-credit search"). No posterior maps are
# saved during training; egr_gp.training.analysis.posterior_maps draws the team model's f and its
# std from a checkpointed model.
defaults:
  - override /model: team
reward:
  kind: egr_team
  features:
    kind: poi_relative
model:
  priors: botorch
