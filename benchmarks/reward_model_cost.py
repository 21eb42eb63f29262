"""Cost of one training iteration's reward work for each reward model; prints one JSON line.

One iteration (the paper's uniform scale: A = 10 agents, B = 32 episodes, T = 50 steps): ingest
B x T = 1600 new points per agent, then posterior mean and std at the B x T x (N_A + 1) = 17,600
counterfactual inputs per agent. Timed (median of 3 for the sparse and neural models, whose
iterations take tens of milliseconds) after 10^3 .. 10^6 observations seen per agent, feature
dimension 3 (``position_count``) and 8 (``sensors``), for the exact GP (window of 1000), the sparse
GP (128 inducing points) and the neural baseline.

Against GPyTorch used three ways (10 agents x 1000 held points, 1024 queries per agent, D = 3,
all in this run): an ``ExactGP`` on the same data with GPyTorch's default settings (fast
computations on, so CG above 800 points: ``default``; importing BoTorch turns them off, so they
are set explicitly), with Cholesky forced (``gpytorch.settings.max_cholesky_size``: ``chol``) and
with LOVE (``gpytorch.settings.fast_pred_var``: ``love``). ``*_first_s`` is the first prediction
after new data (factorisation included), ``*_cached_s`` a second prediction at new queries on the
same data; ``*_over_ours`` divides by the exact model's own first / cached time; ``*_std_err`` is
the largest std difference to the exact posterior (ours equals the closed form, tested).

Hyperparameter fits (10 agents x 256 points, 30 iterations, the trainer's setting): BoTorch's
``fit_gpytorch_mll`` with L-BFGS-B (independent per agent, the default) and with Adam, and the
former hand-written Adam loop on a hand-written Cholesky loss, with the negative log marginal
likelihood per point each reaches. Usage: ``python benchmarks/reward_model_cost.py [--quick]``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import time

import gpytorch
import torch

from egr_gp.models import (
    ExactGPConfig,
    ExactGPRewardModel,
    NeuralRewardModel,
    SparseGPConfig,
    SparseGPRewardModel,
)
from egr_gp.models.gp import fit_exact_mll, kernel_matrix, make_gp, noise, robust_cholesky

A, B, T, N = 10, 32, 50, 10
NEW = B * T
QUERIES = B * T * (N + 1)
HELD, COMPARE_QUERIES = 1000, 1024


def make(name: str, dim: int):
    if name == "exact":
        return ExactGPRewardModel(A, dim, ExactGPConfig(capacity=HELD, fit_every=0))
    if name == "sparse":
        return SparseGPRewardModel(A, dim, SparseGPConfig(n_inducing=128, fit_every=0))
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


def scaling(out: dict, sizes: list[int], dims: list[int]) -> None:
    """Per-iteration cost against the observations seen."""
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


def gpytorch_three_ways(out: dict, dim: int = 3) -> None:
    """GPyTorch's own ExactGP on the exact model's data: default, Cholesky forced, LOVE."""
    gen = torch.Generator().manual_seed(1)
    ours = make("exact", dim)
    ours.observe(*batch(gen, HELD, dim))
    ours.fit()
    xq1 = torch.rand(A, COMPARE_QUERIES, dim, generator=gen, dtype=torch.float64)
    xq2 = torch.rand(A, COMPARE_QUERIES, dim, generator=gen, dtype=torch.float64)
    ours._cache = None
    t0 = time.perf_counter()
    _, std1 = ours.predict(xq1)
    ours_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    _, std2 = ours.predict(xq2)
    ours_cached = time.perf_counter() - t0
    out["ours_first_s"], out["ours_cached_s"] = round(ours_first, 4), round(ours_cached, 4)
    gp = ours.gp
    settings = {
        "default": _gpytorch_defaults,
        "chol": lambda: gpytorch.settings.max_cholesky_size(10**9),
        "love": lambda: gpytorch.settings.fast_pred_var(),
    }
    for name, context in settings.items():
        gp.set_train_data(ours.x, ours.y / ours.y_scale, strict=False)  # drops GPyTorch's caches
        gp.eval()
        times, err = [], 0.0
        with torch.no_grad(), context():
            for xq, ref in ((xq1, std1), (xq2, std2)):
                t0 = time.perf_counter()
                f = gp(xq)
                std = f.variance.clamp_min(0).sqrt() * ours.y_scale
                f.mean  # noqa: B018 - force the mean too
                times.append(time.perf_counter() - t0)
                err = max(err, float((std - ref).abs().max()))
        out[f"gpytorch_{name}_first_s"], out[f"gpytorch_{name}_cached_s"] = (
            round(times[0], 4),
            round(times[1], 4),
        )
        out[f"{name}_first_over_ours"] = round(times[0] / ours_first, 2)
        out[f"{name}_cached_over_ours"] = round(times[1] / ours_cached, 2)
        out[f"{name}_std_err"] = float(f"{err:.2g}")


@contextlib.contextmanager
def _gpytorch_defaults():
    """GPyTorch's own defaults (importing BoTorch turns its fast computations off and raises the
    Cholesky size to 4096): CG solves and Lanczos roots above 800 points."""
    with (
        gpytorch.settings.fast_computations(True, True, True),
        gpytorch.settings.max_cholesky_size(800),
    ):
        yield


def _hand_adam(gp, x, y, steps: int, lr: float) -> None:
    """The former hand-written fit: Adam on a dense-Cholesky negative log likelihood."""
    gp.train()
    params = list(gp.covar_module.parameters()) + list(gp.likelihood.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    n = x.shape[-2]
    for _ in range(steps):
        opt.zero_grad()
        k = kernel_matrix(gp, x, x) + torch.diag_embed(noise(gp)[:, None].expand(-1, n))
        lower = robust_cholesky(k)
        alpha = torch.cholesky_solve(y.unsqueeze(-1), lower).squeeze(-1)
        log_det = 2 * lower.diagonal(dim1=-2, dim2=-1).log().sum(-1)
        (0.5 * ((y * alpha).sum(-1) + log_det) / n).sum().backward()
        opt.step()
    gp.eval()


def fits(out: dict, dim: int = 3, n: int = 256, steps: int = 30) -> None:
    gen = torch.Generator().manual_seed(2)
    x = torch.rand(A, n, dim, generator=gen, dtype=torch.float64)
    y = torch.sin(8 * x[..., 0]) * (x[..., 2] > 0.5) + 0.1 * torch.randn(
        A, n, generator=gen, dtype=torch.float64
    )
    y = y / y.square().mean().sqrt()

    def fresh():
        return make_gp(
            "rbf",
            A,
            dim,
            noise_floor=1e-4,
            noise_init=0.01,
            outputscale_init=1.0,
            lengthscale_init=0.2,
        )

    def nll(gp) -> float:
        with torch.no_grad():
            k = kernel_matrix(gp, x, x) + torch.diag_embed(noise(gp)[:, None].expand(-1, n))
            lower = robust_cholesky(k)
            alpha = torch.cholesky_solve(y.unsqueeze(-1), lower).squeeze(-1)
            log_det = 2 * lower.diagonal(dim1=-2, dim2=-1).log().sum(-1)
            return float((0.5 * ((y * alpha).sum(-1) + log_det) / n).mean())

    runs = {
        "fit_lbfgs": lambda gp: fit_exact_mll(gp, x, y, steps=steps, optimizer="lbfgs"),
        "fit_adam": lambda gp: fit_exact_mll(gp, x, y, steps=steps, optimizer="adam"),
        "fit_hand_adam": lambda gp: _hand_adam(gp, x, y, steps, 0.05),
    }
    for name, run in runs.items():
        gp = fresh()
        t0 = time.perf_counter()
        run(gp)
        out[f"{name}_s"] = round(time.perf_counter() - t0, 3)
        out[f"{name}_nll"] = round(nll(gp), 4)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true", help="10^3 and 10^4 only, one dimension")
    args = p.parse_args()
    sizes = [10**3, 10**4] if args.quick else [10**3, 10**4, 10**5, 10**6]
    dims = [3] if args.quick else [3, 8]
    out: dict[str, object] = {
        "benchmark": "reward_model_cost",
        "torch": torch.__version__,
        "gpytorch": gpytorch.__version__,
        "threads": torch.get_num_threads(),
        "agents": A,
        "new_points": NEW,
        "queries_per_agent": QUERIES,
    }
    gpytorch_three_ways(out)
    fits(out)
    scaling(out, sizes, dims)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
