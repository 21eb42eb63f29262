"""What each learned method's training iteration costs against D++ with the functional form, and
what D++'s iteration costs against its bare rollout; prints one JSON line.

The worlds are the paper profile's: the calibrated tight world (``experiment=uniform_tight``: 10
rovers, 6 POIs, coupling 3, T = 30) and the coupling sweep's coupling-9 world
(``experiment=coupling_sweep env.layout.coupling=9``: 22 rovers, K = 8, T = 50). Every method
runs as the profile runs it: the learned rows with ``reward.plus_queries=needed`` on both, 10
seeds on the seed axis (``trainer.seed_batch=10``, B = 32 worlds each), one torch thread,
diagnostics off.

Per method, one warm-up iteration, then ``--iterations`` timed iterations (the warm-up is the
first observe: no refit is due before the fifth). An iteration in which any seed's model refits
is a refit iteration; ``<method>_s_per_it`` is the mean of the others (steady), and the mean
"refits included" adds each refit's extra time (a refit iteration's time less the steady mean,
averaged over the refits measured) at the profile's rate: the schedule of the world's
``model.fit_every`` / ``model.fit_growth`` over its ``trainer.iterations`` (5 refits in 300
iterations on both worlds). ``<method>_over_dpp`` is that mean over D++'s mean
(``c9_<method>_over_dpp`` at coupling 9).

``dpp_over_rollout``: D++'s mean training iteration over the bare rollout of the same worlds
(``Trainer.rollout`` under ``torch.no_grad``: env steps and the policies' sampling, no graph),
on the tight world.

``--diagnostics K``: also the diagnostics' cost at coupling 9, each learned method's mean
iteration with them over its mean without, over the same ``2 K`` timed iterations:
``c9_<method>_diag<K>_over_plain`` with ``trainer.diagnostics=true trainer.diagnostics_every=K``
(every ``z_{+n}`` asked at those iterations beside the needed ones) and
``c9_<method>_diag_queried_over_plain`` with ``trainer.diagnostics_plus=queried`` at every
iteration (the queried ``z_{+n}`` scored, as the paper profile runs them; several minutes more).

Usage: ``python benchmarks/method_cost.py`` (about 2.5 minutes on 2 cores; ``--iterations``, the
timed iterations per method, default 6, at least 6 so that the first refit at iteration 5 is
measured; ``--quick``: one world, two iterations, for the smoke test).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # paper/ beside egr_gp/

from egr_gp.models.gp import fit_due  # noqa: E402
from egr_gp.training.trainer import Trainer  # noqa: E402
from paper.configs import compose  # noqa: E402

LEARNED = ("egr_sparse", "egr_local_eq4", "egr_team_botorch", "nn")
WORLDS = {  # name prefix -> (overrides, overrides of the learned rows)
    "": (["experiment=uniform_tight"], ["reward.plus_queries=needed"]),
    "c9_": (
        ["experiment=coupling_sweep", "env.layout.coupling=9"],
        ["reward.plus_queries=needed"],
    ),
}
COMMON = [
    "trainer.seed=0",
    "trainer.seed_batch=10",
    "trainer.threads=1",
    "trainer.diagnostics=false",
    "trainer.progress=false",
    "trainer.posterior_maps=[]",
]


def refits_per_iteration(config) -> float:
    """The share of a run's iterations that refit (the model's schedule over the run)."""
    model = config.model
    if model is None or not getattr(model, "fit_every", 0):
        return 0.0
    runs = config.trainer.iterations
    fits = sum(fit_due(c, model.fit_every, model.fit_growth) for c in range(1, runs + 1))
    return fits / runs


def method_times(overrides: list[str], iterations: int) -> dict[str, float]:
    """Steady and refits-included mean seconds per iteration of one configured method."""
    _, config = compose([*COMMON, *overrides])
    with tempfile.TemporaryDirectory() as out:
        trainer = Trainer(config, out)
        trainer.iteration()  # warm-up
        trainer.iteration_index += 1
        steady, refit = [], []
        for _ in range(iterations):
            fits = [m.n_fits if m is not None else 0 for m in trainer.models]
            start = time.perf_counter()
            trainer.iteration()
            took = time.perf_counter() - start
            trainer.iteration_index += 1  # as run() counts (the diagnostics' schedule reads it)
            refitted = any(
                m is not None and m.n_fits > f for m, f in zip(trainer.models, fits, strict=True)
            )
            (refit if refitted else steady).append(took)
    base = statistics.fmean(steady)
    extra = statistics.fmean(refit) - base if refit else 0.0
    return {
        "all": statistics.fmean(steady + refit),  # every timed iteration
        "steady": base,
        # a refit cheaper than the iterations' noise (a negative extra) adds nothing
        "mean": base + refits_per_iteration(config) * max(extra, 0.0),
        "refit_extra": extra,
        "refits": len(refit),
    }


def rollout_time(overrides: list[str], iterations: int) -> float:
    """Mean seconds of the trainer's rollout alone, without gradients."""
    _, config = compose([*overrides, *COMMON])
    with tempfile.TemporaryDirectory() as out, torch.no_grad():
        trainer = Trainer(config, out)
        trainer.rollout()
        times = []
        for _ in range(iterations):
            start = time.perf_counter()
            trainer.rollout()
            times.append(time.perf_counter() - start)
    return statistics.fmean(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=6, help="timed iterations per method")
    p.add_argument("--quick", action="store_true", help="the tight world, 2 iterations")
    p.add_argument("--diagnostics", type=int, metavar="K", help="also the diagnostics' cost")
    args = p.parse_args()
    if args.iterations < 1:
        p.error(f"--iterations must be >= 1, got {args.iterations}")
    if args.diagnostics is not None and args.diagnostics < 2:
        p.error(f"--diagnostics must be >= 2 (beside needed queries), got {args.diagnostics}")
    iterations = 2 if args.quick else args.iterations
    worlds = {"": WORLDS[""]} if args.quick else WORLDS
    torch.set_num_threads(1)
    out: dict[str, object] = {
        "benchmark": "method_cost",
        "torch": torch.__version__,
        "threads": 1,
        "seeds": 10,
        "iterations": iterations,
    }
    start = time.perf_counter()
    for prefix, (world, learned) in worlds.items():
        dpp = method_times([*world, "method=dpp"], iterations)
        out[f"{prefix}dpp_s_per_it"] = round(dpp["mean"], 4)
        if prefix == "":
            rollout = rollout_time([*world, "method=dpp"], iterations)
            out["rollout_s"] = round(rollout, 4)
            out["dpp_over_rollout"] = round(dpp["mean"] / rollout, 2)
        for method in LEARNED:
            t = method_times([*world, f"method={method}", *learned], iterations)
            out[f"{prefix}{method}_s_per_it"] = round(t["steady"], 4)
            out[f"{prefix}{method}_mean_s_per_it"] = round(t["mean"], 4)
            out[f"{prefix}{method}_refit_s"] = round(t["refit_extra"], 3)
            out[f"{prefix}{method}_over_dpp"] = round(t["mean"] / dpp["mean"], 2)
    if args.diagnostics:
        k = args.diagnostics
        world, learned = WORLDS["c9_"]
        for method in LEARNED:
            base = [*world, f"method={method}", *learned]
            # the same 2 K iterations (refits included) with and without the diagnostics
            plain = method_times(base, 2 * k)["all"]
            diag = [*base, "trainer.diagnostics=true", f"trainer.diagnostics_every={k}"]
            out[f"c9_{method}_diag{k}_over_plain"] = round(
                method_times(diag, 2 * k)["all"] / plain, 2
            )
            queried = [*base, "trainer.diagnostics=true", "trainer.diagnostics_plus=queried"]
            out[f"c9_{method}_diag_queried_over_plain"] = round(
                method_times(queried, 2 * k)["all"] / plain, 2
            )
    out["wall_s"] = round(time.perf_counter() - start, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
