# Sparse GP: 64 fixed inducing points (enough for the 3-D position_count features; use 128-256
# with reward.features.kind=sensors), streaming sufficient statistics: the affordable GP.
kind: sparse
n_inducing: 64
