# @package _global_
# The paper's second experiment (sec. 6.2, Figs. 2b, 5, 7): an inner ring of 6 POIs worth 5 and an
# outer ring of 6 worth 15, coupling 3, observation radius 3, rovers starting at the centre (the
# defaults of the concentric layout). Episode length 12: rovers reach the inner ring in about 3
# moves and the outer in about 10, so a plan can observe at most 6 of the 12 POIs (50 %; the
# paper's "about 40 %"): scripted teams that sweep the inner ring score G = 30 (6 POIs), teams
# that go straight out score G = 45 (3 POIs) (tests/training/test_experiments.py measures both).
# D++ should settle on the inner ring, EGR leave it.
defaults:
  - override /env: concentric
env:
  n_rovers: 10
  episode_length: 12
reward:
  std_units: reward_scale  # as in experiment/uniform
model:  # the GP methods' (a method without a model clears it)
  # refit after 5, 15, 35, 75, 155 iterations: hyperparameters follow the early data, and
  # refits (~1.5 s each on one core) stay a small part of the run
  fit_every: 5
  fit_growth: 2.0
trainer:
  iterations: 300
  checkpoint_every: 50
  progress: false
