"""What a sparse-GP refit costs and how well it fits, with the default settings and the former
ones, measured in the same run; prints one JSON line.

The data are the trainer's own: EGR with the sparse GP on the default world (10 rovers, B = 32,
T = 50) runs ``--iterations`` iterations per seed, and the model's state is captured before each
scheduled refit (every ``fit_every`` = 10 observe calls: 10 agents x 1000 reservoir points,
D = 3, M = 64), with the next iteration's observations (1600 per agent, which no fit has seen)
held out. Each setting then refits those states in order, keeping its own hyperparameters and
inducing inputs from one refit to the next (warm starts, as in training), and is scored after
each refit by the predictive NLL per point of the held-out observations (targets in the
reservoir's unit scale; lower is better) and the collapsed bound per point on the reservoir.

Settings: ``new`` is :class:`~egr_gp.models.SparseGPConfig` as it is; ``old`` the former
defaults (30 L-BFGS-B steps, GPyTorch's bound, the process's threads). ``noise``: the former
objective and steps on a random 90% of each reservoir (own chain, not timed): how far the NLL
moves when the data move a little, the yardstick for ``new - old``. Keys: ``*_refit_s`` mean
seconds per refit (``*_first_refit_s`` the first, cold one), ``*_nll_per_point``,
``*_bound_per_point`` (means over seeds and refits), ``dnll_new_old`` and ``dnll_noise_old``
(mean and sd of the per-refit differences of the held-out NLL to ``old``).

Usage: ``python benchmarks/refit_cost.py [--seeds 3] [--iterations 31]``; ``--quick`` (one
seed, 200-point reservoirs, about 15 s) is a smoke test whose numbers mean nothing.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import functools
import json
import math
import statistics
import tempfile
import time

import torch

import egr_gp.models.sparse as sparse_module
from egr_gp.models import SparseGPConfig, SparseGPRewardModel
from egr_gp.models.gp import noise, parameters_snapshot, restore_parameters
from egr_gp.models.sgpr import collapsed_bound, fit_sgpr
from egr_gp.training.config import Config, RewardConfig, TrainerConfig
from egr_gp.training.trainer import Trainer

OLD = {"fit_steps": 30, "fit_threads": None}
# the former refits evaluated the bound through GPyTorch's operators (fit_sgpr's bound="gpytorch",
# no setting of the model any more: the refits use the direct bound, the same objective)
OLD_BOUND = "gpytorch"


def capture(seed: int, iterations: int, model: SparseGPConfig) -> list[tuple[dict, tuple]]:
    """``[(state before a scheduled refit, (x [A, n, D], y [A, n]) of the next observe)]``, from
    a training run on one torch thread (the process's thread count is put back afterwards)."""
    threads = torch.get_num_threads()
    try:
        return _capture(seed, iterations, model)
    finally:
        torch.set_num_threads(threads)


def _capture(seed: int, iterations: int, model: SparseGPConfig) -> list[tuple[dict, tuple]]:
    trainer = TrainerConfig(
        iterations=iterations, batch_size=32, progress=False, seed=seed, threads=1
    )
    cfg = Config(reward=RewardConfig(kind="egr"), model=model, trainer=trainer)
    states, batches = [], []
    with tempfile.TemporaryDirectory() as out:
        trainer = Trainer(cfg, out)
        m = trainer.model
        fit, observe = m.fit, m.observe

        def capturing_fit() -> None:
            states.append(copy.deepcopy(m.state_dict()))
            fit()

        def capturing_observe(x, y) -> None:
            if len(batches) < len(states):
                batches.append((x.clone(), y.clone()))
            observe(x, y)

        m.fit, m.observe = capturing_fit, capturing_observe
        for _ in range(iterations):
            trainer.iteration()
            trainer.iteration_index += 1
    return list(zip(states, batches, strict=False))


def score(m: SparseGPRewardModel, held: tuple) -> tuple[float, float]:
    """(held-out predictive NLL per point, collapsed bound per point on the reservoir)."""
    x, y = (t.double() for t in held)
    s = m.y_scale
    with torch.no_grad():
        mean, std = m.predict(x)
        var = std.square() / s**2 + noise(m.gp)[:, None]
        nll = 0.5 * torch.log(2 * math.pi * var) + 0.5 * ((y - mean) / s).square() / var
        kernel, mem = m.gp.covar_module, m.memory
        bound = collapsed_bound(kernel, noise(m.gp), m.inducing, mem.x, mem.y / s)
    return float(nll.mean()), float(bound.mean())


def chain(
    captured: list, config: SparseGPConfig, subset_seed: int | None = None, bound: str = "direct"
) -> list[dict]:
    """Refit every captured state in order, each from this setting's previous fit, the bound
    evaluated the ``bound`` way (:func:`~egr_gp.models.sgpr.fit_sgpr`)."""
    refit, sparse_module.fit_sgpr = sparse_module.fit_sgpr, functools.partial(fit_sgpr, bound=bound)
    try:
        return _chain(captured, config, subset_seed)
    finally:
        sparse_module.fit_sgpr = refit


def _chain(captured: list, config: SparseGPConfig, subset_seed: int | None) -> list[dict]:
    own, rows = None, []
    for k, (state, held) in enumerate(captured):
        agents, _, dim = state["inducing"].shape
        m = SparseGPRewardModel(agents, dim, config)
        m.load_state_dict(state)
        if subset_seed is not None:
            m.memory.generator.manual_seed(1000 * subset_seed + k)
        if own is not None:
            restore_parameters(m.gp, own[0])
            m.inducing = own[1].clone()
        t0 = time.perf_counter()
        m.fit()
        seconds = time.perf_counter() - t0
        own = (parameters_snapshot(m.gp), m.inducing.clone())
        nll, bound = score(m, held)
        rows.append({"s": seconds, "nll": nll, "bound": bound, "first": k == 0})
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=3, help="training runs (seeds 1000, 1001, ...)")
    p.add_argument("--iterations", type=int, default=31, help="trainer iterations per seed")
    p.add_argument("--quick", action="store_true", help="smoke test: tiny, numbers meaningless")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=INT",
        help="a SparseGPConfig field of `new` (a candidate), e.g. --set fit_steps=10",
    )
    args = p.parse_args(argv)
    if args.seeds < 1 or args.iterations < 11:
        p.error("--seeds must be >= 1 and --iterations >= 11 (the first refit is at 10)")
    new, old_settings = SparseGPConfig(), dict(OLD)
    for item in args.set:
        field, _, value = item.partition("=")
        if field not in ("fit_steps", "fit_points", "n_inducing") or not value.isdigit():
            p.error(f"--set takes fit_steps, fit_points or n_inducing = an integer, got {item!r}")
        new = dataclasses.replace(new, **{field: int(value)})
    if args.quick:  # every path, tiny: 2-step fits of 200 points
        new = dataclasses.replace(new, fit_capacity=200, fit_points=200, fit_every=2, fit_steps=2)
        args.seeds, args.iterations = 1, 3
        old_settings["fit_steps"] = 2
    old = dataclasses.replace(new, **old_settings)
    yardstick = dataclasses.replace(old, fit_threads=1, fit_points=int(0.9 * new.fit_capacity))
    runs = {"new": [], "old": [], "noise": []}
    for seed in range(1000, 1000 + args.seeds):
        captured = capture(seed, args.iterations, new)
        runs["new"] += chain(captured, new)
        runs["old"] += chain(captured, old, bound=OLD_BOUND)
        runs["noise"] += chain(captured, yardstick, subset_seed=seed)
    out: dict[str, object] = {
        "benchmark": "refit_cost",
        "quick": args.quick,
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "seeds": args.seeds,
        "refits": len(runs["new"]),
        "agents": 10,
        "reservoir_points": new.fit_capacity,
        "inducing": new.n_inducing,
        "new": {
            **{k: getattr(new, k) for k in (*OLD, "fit_points", "learn_inducing")},
            "fit_bound": "direct",
        },
        "old": {**old_settings, "fit_bound": OLD_BOUND},
    }
    for name in ("new", "old"):
        rows = runs[name]
        out[f"{name}_refit_s"] = round(statistics.fmean(r["s"] for r in rows), 3)
        first = [r["s"] for r in rows if r["first"]]
        out[f"{name}_first_refit_s"] = round(statistics.fmean(first), 3)
    out["refit_speedup"] = round(out["old_refit_s"] / out["new_refit_s"], 2)
    for name in ("new", "old", "noise"):
        for key in ("nll", "bound"):
            out[f"{name}_{key}_per_point"] = round(statistics.fmean(r[key] for r in runs[name]), 4)
    for name in ("new", "noise"):
        diff = [a["nll"] - b["nll"] for a, b in zip(runs[name], runs["old"], strict=True)]
        sd = statistics.stdev(diff) if len(diff) > 1 else 0.0
        out[f"dnll_{name}_old"] = {"mean": round(statistics.fmean(diff), 4), "sd": round(sd, 4)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
