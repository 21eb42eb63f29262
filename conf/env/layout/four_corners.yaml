# The file layout (egr_gp.domain.layouts.FileLayoutConfig) pointed at the world of the worked
# numbers in docs/domain.md (conf/layout_files/four_corners.yaml, looked up in this configuration
# folder when the working directory has no such file). `env/layout=file env.layout.path=...`
# reads a file of your own.
defaults:
  - file
  - _self_
path: layout_files/four_corners.yaml
