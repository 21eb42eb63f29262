# The uniform layout: egr_gp.domain.layouts.UniformLayoutConfig (registered as uniform_schema); its
# defaults are the dataclass's, so nothing is restated here.
defaults:
  - uniform_schema
