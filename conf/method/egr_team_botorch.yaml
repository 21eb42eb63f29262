# @package _global_
# Method "EGR, team GP, BoTorch's priors" (issue 19, 1b): egr_team with BoTorch's default
# hyperparameter priors (model.priors=botorch: the dimension-scaled LogNormal on the lengthscales,
# egr_gp/models/priors.py). The learned-credit search's team selection once its table was complete
# (tuning seeds 1000-1009 on the round-3 tight world, paper/results/search/uniform_tight.csv, candidate
# egr_team_botorch, 2026-12-18): two of the goal's four bars, as egr_team and egr_team_gamma, and
# the rule's tie-break, the gradient cosine's lower end, 0.437 against 0.414 and 0.360.
defaults:
  - egr_team
model:
  priors: botorch
