"""Cost of one training iteration's reward work for each reward model; prints one JSON line.

One iteration (the paper's uniform scale: A = 10 agents, B = 32 episodes, T = 50 steps): ingest
B x T = 1600 new points per agent, then posterior mean and std at the B x T x (N_A + 1) = 17,600
counterfactual inputs per agent (z_{-i} and z_{+n}, n = 1 .. 9, for every step of every episode).
Timed (median of 3 iterations for the sparse and neural models, whose iterations take tens of
milliseconds) after 10^3, 10^4, 10^5 and 10^6 observations seen per agent, for feature dimension 3
(``position_count``) and 8 (``sensors``), for the exact GP (window of 1000), the sparse GP (128
inducing points) and the neural baseline.

``exact_vs_gpytorch_D{d}``: the same work through GPyTorch's straightforward path, an ``ExactGP``
rebuilt on the same retained data (``set_train_data``) and evaluated with default settings (CG
above 800 points), against the exact model, on 1600 new points and 1024 queries per agent (the
straightforward path needs minutes for the full query set); both in this run, the ratio is
theirs / ours. Usage: ``python benchmarks/reward_model_cost.py [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

from egr_gp.models import (
    ExactGPConfig,
    ExactGPRewardModel,
    NeuralRewardModel,
    SparseGPConfig,
    SparseGPRewardModel,
)

A, B, T, N = 10, 32, 50, 10
NEW = B * T
QUERIES = B * T * (N + 1)


def make(name: str, dim: int):
    if name == "exact":
        return ExactGPRewardModel(A, dim, ExactGPConfig(capacity=1000))
    if name == "sparse":
        return SparseGPRewardModel(A, dim, SparseGPConfig(n_inducing=128))
    return NeuralRewardModel(A, dim)


def batch(gen, n: int, dim: int):
    x = torch.rand(A, n, dim, generator=gen, dtype=torch.float64)
    y = (x[..., 0] > 0.7).double() * 5 * torch.rand(A, n, generator=gen, dtype=torch.float64)
    return x, y


def iteration(model, gen, dim: int, queries: int = QUERIES) -> float:
    x, y = batch(gen, NEW, dim)
    xq = torch.rand(A, queries, dim, generator=gen, dtype=torch.float64)
    t0 = time.perf_counter()
    model.observe(x, y)
    model.predict(xq)
    return time.perf_counter() - t0


def gpytorch_iteration(model: ExactGPRewardModel, gen, dim: int, queries: int) -> float:
    """The straightforward path: rebuild the ExactGP on the retained data, default settings."""
    x, y = batch(gen, NEW, dim)
    xq = torch.rand(A, queries, dim, generator=gen, dtype=torch.float64)
    t0 = time.perf_counter()
    held_x = torch.cat([model.x, x], dim=1)[:, -model.config.capacity :]
    held_y = torch.cat([model.y, y], dim=1)[:, -model.config.capacity :]
    gp = model.gp
    gp.set_train_data(held_x, held_y / model.y_scale, strict=False)
    gp.eval()
    with torch.no_grad():
        f = gp(xq)
        f.mean, f.variance  # noqa: B018 - force evaluation
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true", help="10^3 and 10^4 only, one dimension")
    args = p.parse_args()
    sizes = [10**3, 10**4] if args.quick else [10**3, 10**4, 10**5, 10**6]
    dims = [3] if args.quick else [3, 8]
    out: dict[str, object] = {
        "benchmark": "reward_model_cost",
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "agents": A,
        "new_points": NEW,
        "queries_per_agent": QUERIES,
    }
    for dim in dims:
        for name in ("exact", "sparse", "neural"):
            gen = torch.Generator().manual_seed(0)
            model = make(name, dim)
            seen = 0
            for size in sizes:
                while seen < size - NEW:  # warm up in bulk to `size` observations seen
                    chunk = min(100_000, size - NEW - seen)
                    model.observe(*batch(gen, chunk, dim))
                    seen += chunk
                # median of 3 iterations for the cheap models (tens of ms: noise-prone)
                reps = 1 if name == "exact" else 3
                times = [iteration(model, gen, dim) for _ in range(reps)]
                out[f"{name}_D{dim}_s_at_{size:.0e}"] = round(statistics.median(times), 4)
                seen += NEW * reps
                if size == sizes[0]:  # hyperparameters as after a scheduled refit (timed apart)
                    t0 = time.perf_counter()
                    model.fit()
                    out[f"{name}_D{dim}_fit_s"] = round(time.perf_counter() - t0, 3)
            first_big = out[f"{name}_D{dim}_s_at_1e+04"]
            last = out[f"{name}_D{dim}_s_at_{sizes[-1]:.0e}"]
            out[f"{name}_D{dim}_ratio_last_over_1e4"] = round(last / first_big, 3)
        ours_model = make("exact", dim)
        gen = torch.Generator().manual_seed(1)
        ours_model.observe(*batch(gen, 1000, dim))
        ours = iteration(ours_model, gen, dim, queries=1024)
        theirs = gpytorch_iteration(ours_model, gen, dim, queries=1024)
        out[f"exact_vs_gpytorch_D{dim}"] = round(theirs / ours, 2)
        out[f"exact_1024q_s_D{dim}"] = round(ours, 4)
        out[f"gpytorch_1024q_s_D{dim}"] = round(theirs, 4)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
