# A layout read from a YAML or JSON file (see FileLayoutConfig): by default the world of the spec's
# worked numbers, with its six rovers. A relative path is taken from the working directory first,
# then from this configuration folder (so the shipped files work from anywhere).
n_rovers: 6
layout:
  kind: file
  path: layout_files/four_corners.yaml
  default_value: 1.0
  default_radius: 3.0
  default_coupling: 3
