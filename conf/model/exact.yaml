# Exact GP over a window of the latest 1000 points per agent (own cached Cholesky):
# egr_gp.models.ExactGPConfig (registered as exact_schema), whose defaults are not restated here.
defaults:
  - exact_schema
