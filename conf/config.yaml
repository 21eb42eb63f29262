# egr-train: the schema (egr_gp.training.config.Config, every field with a default) composed with
# groups. A bare `egr-train` is `experiment=uniform method=egr_sparse`: the paper's uniform world
# with EGR on a sparse GP per rover. The experiment sets the world and the run (fields only); the
# method sets what each rover learns from: the reward kind, the model (none for g, d, dpp and nn)
# and the features. The method comes last, so that one without a model clears the GP settings an
# experiment sets (model: null). `model` is the schema of the method's model (`override /model:
# sparse` in conf/method/egr_sparse.yaml), not a choice of its own. `variant` and `budget` are
# the paper's groups (paper/conf, on the search path with --config-dir paper/conf): a variant
# changes what the experiment set, a budget the cost of the GP methods (the quick profile's).
defaults:
  - schema
  - env: uniform
  - model: null
  - trainer: default
  - _self_
  - experiment: uniform
  - optional variant: none
  - optional budget: none
  - method: egr_sparse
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
    # written out (not $APP_CONFIG_GROUPS, which would list the stored schemas too);
    # tests/report/test_help.py checks that every shipped method and experiment is listed
    template: |-
      egr-train: train one Gaussian MLP policy per rover with REINFORCE on the reward a method
      gives. A bare `egr-train` runs EGR (a sparse GP per rover) on the paper's uniform world:
      experiment=uniform method=egr_sparse.

      == Methods (method=NAME): what each rover learns from ==
        g                 the system reward G
        d                 the difference reward D, with the functional form
        dpp               D++ with the functional form (the upper bound)
        nn                the neural-network baseline (its network: reward.neural.*)
        egr_sparse        EGR on a sparse GP per rover (default)
        egr_exact         EGR on an exact GP per rover over a reservoir of 200 points
        egr_local         EGR on a sparse GP per rover over POI-relative features
        egr_local_eq4     egr_local with both terms of each difference from the model
        egr_team_botorch  EGR on one additive team GP, fitted centrally (BoTorch's priors)

      == Experiments (experiment=NAME): the world and the run ==
        uniform               the paper's first experiment: 30 x 30, 10 rovers, 18 POIs (default)
        concentric            the paper's rings: inner POIs worth 5, outer worth 15
        concentric_reversed   the rings with the inner ring the valuable one
        demo                  a small uniform world, about 20 s of training (make demo)
        none                  the schema's defaults, no preset

      == Other groups ==
        env=uniform|concentric|file     the world alone (file: a layout read from a file)
        hydra/launcher=local|slurm      with -m: joblib workers, or SLURM through submitit
        The paper's worlds and variants: --config-dir paper/conf (experiment=uniform_tight, ...).

      == Settings (key=value) ==
        trainer.seed, trainer.seed_batch, trainer.iterations, trainer.batch_size, trainer.lr,
        trainer.device, trainer.threads, trainer.progress, trainer.diagnostics
        env.n_rovers, env.episode_length, env.layout.n_pois, env.layout.coupling
        reward.alpha, reward.std_units, reward.features.kind, reward.plus_queries
        model.* (the methods with a GP: model.n_inducing, model.kernel, model.fit_every, ...)
        resume, hydra.run.dir
      egr-train --cfg job [method=...] prints every key with its value. A bad value stops
      before training with one line naming the field (exit 2).

      == Examples ==
        egr-train                                   # EGR (sparse GP) on the paper's uniform world
        egr-train method=dpp experiment=concentric  # D++ with the functional form, on the rings
        egr-train experiment=uniform method=egr_exact trainer.seed=3
        egr-train -m hydra/launcher=local method=g,d,dpp,nn,egr_sparse trainer.seed=0,1
        egr-train trainer.seed=0 trainer.seed_batch=10   # seeds 0-9 in one process (<run>/seed<k>)
        egr-train method=egr_team_botorch           # one additive team GP, fitted centrally
        egr-train method=egr_local                  # per-rover sparse GPs over poi_relative features
        egr-train --config-dir paper/conf experiment=uniform_tight method=dpp  # a paper world
        egr-train hydra.run.dir=outputs/mine resume=true   # continue the run in outputs/mine
        egr-train resume=outputs/mine               # the same, naming the run directory
        egr-train --cfg job method=dpp              # print the composed config and exit
