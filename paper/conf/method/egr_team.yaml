# @package _global_
# Method "EGR, team GP" with flat hyperparameter priors: the base of the learned-credit search's
# team candidates (paper/credit_search.py composes method=egr_team with model.priors=...) and of
# egr_team_gamma. The toolkit ships the search's selection, egr_team_botorch (egr_team with
# model.priors=botorch); this one stays with the paper's history.
defaults:
  - override /model: team
reward:
  kind: egr_team
  features:
    kind: poi_relative
