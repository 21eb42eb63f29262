# A layout read from a YAML or JSON file (FileLayoutConfig): by default the world of the spec's
# worked numbers, with its six rovers. A relative path is taken from the working directory first,
# then from this configuration folder (so the shipped files work from anywhere).
defaults:
  - layout: four_corners
n_rovers: 6
