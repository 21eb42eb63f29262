# The concentric layout: egr_gp.domain.layouts.ConcentricLayoutConfig (registered as concentric_schema); its
# defaults are the dataclass's, so nothing is restated here.
defaults:
  - concentric_schema
