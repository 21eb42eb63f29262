# egr-train: the schema (egr_gp.training.config.Config, every field with a default) composed with
# groups. Each group option brings its own typed schema (registered in Hydra's ConfigStore by
# egr_gp.training.config) and sets only what differs from it. `method` and `experiment` default to
# their `none` options, so a misspelt option is an error, not a silent default. `variant` (after
# the experiment, so that it changes what the experiment set) is one of the paper's variants.
defaults:
  - schema
  - env: uniform
  - reward: egr
  - model: sparse
  - trainer: default
  - _self_
  - method: none
  - experiment: none
  - optional variant: none
  - override hydra/job_logging: egr

hydra:
  job:
    chdir: false
  # egr-train writes .hydra/{config,hydra,overrides}.yaml itself, after the run's checks pass
  output_subdir: null
  run:
    # microseconds and a per-process suffix: two runs never share a directory
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}_${reward.kind}_${egr_unique:}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}_${egr_unique:}
    subdir: ${hydra.job.num}_${reward.kind}_seed${trainer.seed}
  help:
    app_name: egr-train
    template: |-
      egr-train: train one Gaussian MLP policy per rover with REINFORCE on any reward: G, D,
      D++ with the functional form (dpp), the neural-network baseline (nn) or EGR (a GP reward
      model with optimistic stepping stones).

      == Groups (group=option) ==
      $APP_CONFIG_GROUPS
      == Settings ==
      Any field as key=value (egr-train --cfg job prints them all with their defaults).
      A bad value stops before training with one line naming the field (exit 2).

      == Examples ==
        egr-train                                   # EGR (sparse GP) on the paper's uniform world
        egr-train reward=dpp env=concentric         # D++ with the functional form, on the rings
        egr-train experiment=uniform method=egr_exact trainer.seed=3
        egr-train -m hydra/launcher=local method=g,d,dpp,nn,egr_sparse trainer.seed=0,1
        egr-train trainer.seed=0 trainer.seed_batch=10   # seeds 0-9 in one process (<run>/seed<k>)
        egr-train method=egr_team experiment=uniform_tight  # one additive team GP, fitted centrally
        egr-train method=egr_local                  # per-rover sparse GPs over poi_relative features
        egr-train hydra.run.dir=outputs/mine resume=true   # continue the run in outputs/mine
        egr-train resume=outputs/mine               # the same, naming the run directory
        egr-train --cfg job model=exact             # print the composed config and exit
