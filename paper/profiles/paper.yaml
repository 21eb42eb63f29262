# python -m paper.reproduce --profile paper: every experiment of the paper with 10 seeds, on the
# calibrated worlds, with the learned-credit search's selections beside EGR as the paper writes
# it, on a 2-core machine (two joblib workers, one torch thread each; each job is
# one method's 10 seeds through the seed axis). Each sweep is one `egr-train -m` (Hydra multirun)
# into <root>/<sweep name> (<root>/<group>/<sweep name> for a part of another sweep's grid, reported
# with it); `trainer.seed=0` with `trainer.seed_batch=10` and `resume=auto` are added to each, so
# rerunning the command after an interruption finishes only what is left. The sweeps are in the
# order in which they were run (most informative first; the last one is the most expensive).
# The counterfactual-fidelity diagnostics (trainer.diagnostics) are on wherever a mechanism or a
# credit row reads them.
#
# Methods: egr_sparse is EGR as the paper writes it (a sparse GP per rover over its position and
# neighbour count, stepping stones anywhere; the exact GP, 20x its cost, is `--profile
# ablations`); egr_local_eq4_near the learned-credit search's rover-local selection and
# egr_team_near its team selection (the additive team GP with BoTorch's priors, fitted
# centrally; paper/results/search/uniform_tight.csv, tuning seeds 1000-1009 on the round-3 tight
# world), both with stepping stones within k radii of a POI on every world (the partner-side
# search's rule); nn the neural baseline; dpp (D++ with the functional form, the upper bound),
# d and g. What each part costs: paper/results/timings.json.
# The paper's variants on uniform_tight (variants_tight) are `--profile ablations`.
seeds: 10
n_jobs: 2
# trainer.figures=false: no evaluation PNGs per run (the report draws its figures from each run's
# eval_trajectory.pt and metrics.csv; the PNGs cost about half a second a run).
overrides: [trainer.threads=1, trainer.progress=false, trainer.figures=false, trainer.diagnostics=true]
sweeps:
  # The calibrated tight world (round 4, POI radii U[1.25, 3.0]): untrained rovers never meet at
  # a POI, D++ clears D and G by the margin; the question the learned models are asked. On every
  # world the reference rows (D++, D, G) are the sweep and the learned rows a part of its grid
  # (<world>_learned, group: <world>), run as the coupling sweep's learned rows are: only the
  # z_{+n} Algorithm 1 reads (reward.plus_queries=needed: the same rewards, a third of a per-rover
  # model's cost) and the diagnostics at every iteration over those (trainer.diagnostics_plus=
  # queried: no query more; every diagnostic the claims read is the every-z_{+n} one). The team
  # GP first in its part: its job is the longest, and the other worker runs the rest beside it.
  uniform_tight:
    overrides: [experiment=uniform_tight, "method=dpp,d,g"]
  uniform_tight_learned:
    group: uniform_tight
    overrides: [experiment=uniform_tight, "method=egr_team_near,egr_sparse,egr_local_eq4_near,nn",
                trainer.diagnostics_plus=queried, reward.plus_queries=needed]
  # Fig. 8's upper bound: D++ (and D, the margin's other side, and G, the team rows' other
  # reference) at couplings 2 .. 9 on each coupling's calibrated world
  # (conf/experiment/coupling_sweep.yaml); no diagnostics (no row reads them here). Every learned
  # row of the sweep is a part of this grid (group: coupling_sweep), so one D++ per coupling is
  # the reference of all of them. The report's final_pois.csv says where D++ learns.
  coupling_sweep:
    overrides:
      - experiment=coupling_sweep
      - env.layout.coupling=2,3,4,5,6,7,8,9
      - method=dpp,d,g
      - trainer.diagnostics=false
  # Figs. 3 and 4: EGR vs the neural baseline, D++, D and G on 18 uniform POIs, coupling 3, and
  # the search's two selections (the learned rows as on uniform_tight).
  uniform:
    overrides: [experiment=uniform, "method=dpp,d,g"]
  uniform_learned:
    group: uniform
    overrides: [experiment=uniform, "method=egr_team_near,egr_sparse,egr_local_eq4_near,nn",
                trainer.diagnostics_plus=queried, reward.plus_queries=needed]
  # Figs. 5 and 7: outer ring worth 15, inner ring worth 5.
  concentric:
    overrides: [experiment=concentric, "method=dpp,d,g"]
  concentric_learned:
    group: concentric
    overrides: [experiment=concentric, "method=egr_team_near,egr_sparse,egr_local_eq4_near,nn",
                trainer.diagnostics_plus=queried, reward.plus_queries=needed]
  # Fig. 6: the values reversed.
  concentric_reversed:
    overrides: [experiment=concentric_reversed, "method=dpp,d,g"]
  concentric_reversed_learned:
    group: concentric_reversed
    overrides:
      [experiment=concentric_reversed, "method=egr_team_near,egr_sparse,egr_local_eq4_near,nn",
       trainer.diagnostics_plus=queried, reward.plus_queries=needed]
  # Fig. 8's claims: EGR as written (stones anywhere), the search's rover-local and team
  # selections with stepping stones within k radii of a POI (egr_*_near, 2026-12-20) and the NN
  # baseline at couplings 2 .. 9, a part of coupling_sweep's grid (one multirun, so that its jobs
  # keep both workers busy: the highest couplings and the team GP, the longest jobs, first). The
  # models answer only the z_{+n} Algorithm 1 reads (reward.plus_queries=needed: the same
  # rewards, a third of the per-rover models' cost at 20 rovers, a fifth of the team GP's at
  # coupling 9), and the diagnostics at every iteration over those (trainer.diagnostics_plus=
  # queried; asking every z_{+n} again, diagnostics_every=10, doubled the team GP's cost at
  # coupling 9), which the coupling claims read; the team GP's cost still grows with N^2 (22
  # rovers at coupling 9).
  coupling_sweep_learned:
    group: coupling_sweep
    overrides:
      - experiment=coupling_sweep
      - env.layout.coupling=9,8,7,6,5,4,3,2
      - method=egr_team_near,egr_local_eq4_near,egr_sparse,nn
      - trainer.diagnostics_plus=queried
      - reward.plus_queries=needed
