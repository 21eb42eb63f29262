# @package _global_
# Method "EGR, team GP, Gamma priors": egr_team with BoTorch's former Gamma priors
# on the lengthscales and outputscale (model.priors=gamma). The learned-credit search's selection
# for the team family once its last rows were in (tuning seeds 1000-1009 on the round-3 tight
# world, paper/results/search/uniform_tight.csv: candidate egr_team_gamma, 2026-12-16, over egr_team by
# the rule's tie-break, the gradient cosine's lower end 0.41 against 0.36); a method of its own so
# that a sweep can compare it with the others in one multirun.
defaults:
  - egr_team
model:
  priors: gamma
