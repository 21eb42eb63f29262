# A layout file: egr_gp.domain.layouts.FileLayoutConfig (registered as file_schema), pointed at
# the spec's worked example (conf/layout_files/four_corners.yaml).
defaults:
  - file_schema
  - _self_
path: layout_files/four_corners.yaml
