# egr-train: the schema (egr_gp.training.config.Config, every field with a default) composed with
# groups. Each group option brings its own typed schema (registered in Hydra's ConfigStore by
# egr_gp.training.config) and sets only what differs from it.
defaults:
  - schema
  - env: uniform
  - reward: egr
  - model: sparse
  - trainer: default
  - _self_
  - optional method: null
  - optional experiment: null

hydra:
  job:
    chdir: false
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${reward.kind}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${reward.kind}_seed${trainer.seed}
