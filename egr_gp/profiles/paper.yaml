# egr-reproduce --profile paper: every experiment of the paper with 10 seeds, the calibrated
# uniform_tight world with 10 seeds, and the paper's variants on it with 5, on this 2-core machine
# (two joblib workers, one torch thread each; the wall time of the last run is in REPRODUCTION.md,
# budget 2 hours). Each sweep is one `egr-train -m` (Hydra multirun) into <root>/<sweep name>;
# `trainer.seed=range(0, seeds)` and `resume=auto` are added to each, so rerunning the command
# after an interruption finishes only what is left. The counterfactual-fidelity diagnostics
# (trainer.diagnostics) are on wherever a mechanism row or a variant reads them.
# The older EGR ablations on the uniform world (alpha, std transform, kernel, features, inducing
# points, exact-GP capacity, threshold, alpha on the rings) are `--profile ablations`.
seeds: 10
n_jobs: 2
overrides: [trainer.threads=1, trainer.progress=false, trainer.diagnostics=true]
sweeps:
  # Figs. 3 and 4: EGR (exact GP; sparse GP second) vs the neural baseline, D++ (functional form,
  # the upper bound), D and G on 18 uniform POIs, coupling 3.
  uniform:
    overrides: [experiment=uniform, "method=egr_exact,egr_sparse,nn,dpp,d,g"]
  # The same question on a world that poses it (issue 12): untrained rovers almost never meet at
  # a POI (calibration criteria in conf/experiment/uniform_tight.yaml, judged by the report).
  uniform_tight:
    overrides: [experiment=uniform_tight, "method=egr_exact,egr_sparse,nn,dpp,d,g"]
  # The variants the paper admits, one change each to EGR (sparse GP) on uniform_tight, 5 seeds.
  variants_tight:
    seeds: 5
    overrides: [experiment=uniform_tight, method=egr_sparse,
                "variant=none,stones_anywhere,eq4,sensors,alpha0,count_cap"]
  # Figs. 5 and 7: outer ring worth 15, inner ring worth 5. EGR is the sparse GP here (the exact
  # GP, 3x its time, is compared on the uniform worlds; --profile ablations runs it here).
  concentric:
    overrides: [experiment=concentric, "method=egr_sparse,nn,dpp,d,g"]
  # Fig. 6: the values reversed.
  concentric_reversed:
    overrides: [experiment=concentric_reversed, "method=egr_sparse,nn,dpp,d,g"]
  # Fig. 8: coupling 2 .. 9, the methods its claims compare (EGR sparse GP, NN, D++); no
  # diagnostics (no mechanism row reads them here, and they would cost a quarter of the budget).
  coupling_sweep:
    overrides:
      - experiment=coupling_sweep
      - env.layout.coupling=2,3,4,5,6,7,8,9
      - method=egr_sparse,nn,dpp
      - trainer.diagnostics=false
