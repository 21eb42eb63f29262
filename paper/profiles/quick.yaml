# python -m paper.reproduce --profile quick (CI, a few minutes): the paper profile's sweeps, every method and
# ablation value, at toy size: 2 seeds, 4 iterations of 4 episodes, couplings 2 and 9 only. It
# checks that everything composes, runs, resumes and is reported; its numbers mean nothing.
base: paper
seeds: 2
overrides: [trainer.iterations=4, trainer.batch_size=4, trainer.map_resolution=8,
            budget=quick]  # the GP methods' refits (paper/conf/budget/quick.yaml)
sweep_overrides:
  coupling_sweep: ["env.layout.coupling=2,9"]
  coupling_sweep_learned: ["env.layout.coupling=9,2"]
