# A layout read from a YAML or JSON file (see FileLayoutConfig): by default the world of the spec's
# worked numbers, with its six rovers. Relative paths are taken from the working directory.
n_rovers: 6
layout:
  kind: file
  path: conf/layout_files/four_corners.yaml
  default_radius: 3.0
  default_coupling: 3
