# Sparse GP with 64 inducing points (enough for the 3-D position_count features; use 128-256 with
# reward.features.kind=sensors) and streaming sufficient statistics: the affordable GP.
# egr_gp.models.SparseGPConfig (registered as sparse_schema), whose defaults are not restated here.
defaults:
  - sparse_schema
