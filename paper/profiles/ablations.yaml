# python -m paper.reproduce --profile ablations: EGR's settings one at a time (5 seeds, 100
# iterations, the uniform world), the exact GP on the rings, and whether optimism moves EGR to the
# outer ring (10 seeds). Not part of the paper profile (its cost); the results of its last run
# are in the repository's history (paper/NOTES.md says where).
seeds: 5
n_jobs: 2
overrides: [trainer.threads=1, trainer.progress=false, trainer.figures=false]  # as the paper's
sweeps:
  ablation_alpha:
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                "reward.alpha=0,0.5,1,2,4"]
  ablation_std:
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                "reward.std_transform=clip,normalize", "reward.std_units=absolute,reward_scale"]
  ablation_kernel:
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                "model.kernel=rbf,matern52,rq"]
  ablation_features:
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                model.n_inducing=128, "reward.features.kind=position_count,sensors"]
  ablation_inducing:
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                "model.n_inducing=16,64,256"]
  ablation_exact:
    overrides: [experiment=uniform, method=egr_exact, trainer.iterations=100,
                "model.capacity=50,100,200"]
  ablation_threshold:
    overrides: [experiment=uniform, method=egr_sparse, trainer.iterations=100,
                "reward.threshold=0,0.05,0.2"]
  # the exact GP on the rings (the paper profile uses the sparse GP there)
  concentric_exact:
    seeds: 10
    overrides: [experiment=concentric, method=egr_exact]
  # Is optimism what moves EGR to the outer ring? alpha 0 (the GP mean alone) against 1.
  ablation_alpha_concentric:
    seeds: 10
    overrides: [experiment=concentric, method=egr_sparse, "reward.alpha=0,1"]
  # The variants the paper admits, one change each to EGR (sparse GP) on uniform_tight with its
  # sensor stone rule (uniform_tight_sensor), 5 seeds
  # (part of the paper profile until its cost moved it here).
  variants_tight:
    overrides: [experiment=uniform_tight_sensor, method=egr_sparse, trainer.diagnostics=true,
                "variant=none,stones_anywhere,eq4,sensors,alpha0,count_cap"]
