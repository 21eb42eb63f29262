# egr-reproduce --profile paper: every experiment of the paper with 10 seeds, and the ablations
# with 5, on this 2-core machine (two joblib workers, one torch thread each). The wall time of the
# last run is in REPRODUCTION.md. Each sweep is one `egr-train -m` (Hydra multirun) into
# <root>/<sweep name>; `trainer.seed=range(0, seeds)` and `resume=auto` are added to each, so
# rerunning the command after an interruption finishes only what is left.
seeds: 10
n_jobs: 2
overrides: [trainer.threads=1, trainer.progress=false]
sweeps:
  # Figs. 3 and 4: EGR (exact GP; sparse GP second) vs the neural baseline, D++ (functional form,
  # the upper bound), D and G on 18 uniform POIs, coupling 3.
  uniform:
    overrides: [experiment=uniform, "method=egr_exact,egr_sparse,nn,dpp,d,g"]
  # Figs. 5 and 7: outer ring worth 15, inner ring worth 5.
  concentric:
    overrides: [experiment=concentric, "method=egr_exact,egr_sparse,nn,dpp,d,g"]
  # Fig. 6: the values reversed.
  concentric_reversed:
    overrides: [experiment=concentric_reversed, "method=egr_exact,egr_sparse,nn,dpp,d,g"]
  # Fig. 8: coupling 2 .. 9. The exact GP is left out here (about 3x the sparse GP's time; the
  # uniform and concentric sweeps compare the two); the sparse GP is the EGR row.
  coupling_sweep:
    overrides:
      - experiment=coupling_sweep
      - env.layout.coupling=2,3,4,5,6,7,8,9
      - method=egr_sparse,nn,dpp,d,g
  # Ablations of EGR (sparse GP) on the uniform world: 5 seeds, 100 iterations each (the
  # D++ and EGR curves of the uniform sweep peak by then).
  ablation_alpha:
    seeds: 5
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                "reward.alpha=0,0.5,1,2,4"]
  ablation_std:
    seeds: 5
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                "reward.std_transform=clip,normalize", "reward.std_units=absolute,reward_scale"]
  ablation_kernel:
    seeds: 5
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                "model.kernel=rbf,matern52,rq"]
  ablation_features:
    seeds: 5
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                model.n_inducing=128, "reward.features.kind=position_count,sensors"]
  ablation_inducing:
    seeds: 5
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                "model.n_inducing=16,64,256"]
  ablation_exact:
    seeds: 5
    overrides: [experiment=uniform, method=egr_exact, trainer.iterations=100,
                "model.capacity=50,100,200"]
  ablation_threshold:
    seeds: 5
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                "reward.threshold=0,0.05,0.2"]
  # Is optimism what moves EGR to the outer ring? The concentric world with alpha 0 (Algorithm 1
  # on the GP mean alone) against 1, 10 seeds, full length (the NN baseline also moves outward).
  ablation_alpha_concentric:
    overrides: [experiment=concentric, method=egr_sparse, "reward.alpha=0,1"]
