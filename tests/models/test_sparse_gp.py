"""The sparse GP stays informative: fitted to the collapsed SGPR bound it recovers a smooth signal
under a ripple finer than its inducing points can hold, where the exact likelihood of its
reservoir (the former fit) does not; its cost per iteration stays flat in the data seen. The
refits' bound, computed directly, is GPyTorch's."""

from __future__ import annotations

import functools
import math

import gpytorch
import pytest
import torch
from gpytorch.mlls import ExactMarginalLogLikelihood

from egr_gp.models import SparseGPConfig, SparseGPRewardModel
from egr_gp.models.gp import make_gp, noise, outputscale
from egr_gp.models.sgpr import CollapsedSGPR, collapsed_bound


def _ripple(n: int, gen: torch.Generator):
    """y = 0.8 x2 + 0.5 sin(2 pi x1) + 0.6 sin(45 x0 + 17 x1) + 0.1 N(0, 1), and its smooth part."""
    x = torch.rand(2, n, 3, generator=gen, dtype=torch.float64)
    smooth = 0.8 * x[..., 2] + 0.5 * torch.sin(2 * math.pi * x[..., 1])
    ripple = 0.6 * torch.sin(45 * x[..., 0] + 17 * x[..., 1])
    noise = 0.1 * torch.randn(2, n, generator=gen, dtype=torch.float64)
    return x, smooth + ripple + noise, smooth


def _fit(config: SparseGPConfig):
    gen = torch.Generator().manual_seed(0)
    model = SparseGPRewardModel(2, 3, config)
    data = [_ripple(400, gen) for _ in range(10)]  # 4000 points per agent, in 10 batches
    for x, y, _ in data:
        model.observe(x, y)
    model.fit()
    x_test, _, smooth_test = _ripple(600, gen)
    mean, _ = model.predict(x_test)
    y_all = torch.cat([y for _, y, _ in data], dim=1)
    rmse = (mean - smooth_test).square().mean(-1).sqrt()
    rmse_mean = (y_all.mean(-1, keepdim=True) - smooth_test).square().mean(-1).sqrt()
    x_all = torch.cat([x for x, _, _ in data], dim=1)
    _, std_at_data = model.predict(x_all)
    prior = outputscale(model.gp).detach().sqrt() * model.reward_scale
    return rmse / rmse_mean, std_at_data.mean(-1) / prior


@pytest.mark.slow
def test_the_collapsed_bound_keeps_the_sparse_gp_informative():
    rmse_ratio, std_ratio = _fit(SparseGPConfig(n_inducing=64))
    assert (rmse_ratio <= 0.25).all(), rmse_ratio  # at most a quarter of predicting the mean
    assert (std_ratio <= 0.5).all(), std_ratio  # confident where the data are


@pytest.mark.parametrize("learn", [True, pytest.param(False, marks=pytest.mark.slow)])
def test_refits_keep_the_statistics_bounded_and_the_inducing_points_where_asked(learn):
    gen = torch.Generator().manual_seed(1)
    model = SparseGPRewardModel(2, 3, SparseGPConfig(n_inducing=16, learn_inducing=learn))
    start = model.inducing.clone()
    for _ in range(3):
        x, y, _ = _ripple(300, gen)
        model.observe(x, y)
        model.fit()
    assert model.S.shape == (2, 16, 16) and model.memory.n_held == 900
    assert (not torch.allclose(model.inducing, start)) == learn
    state = model.state_dict()
    other = SparseGPRewardModel(2, 3, SparseGPConfig(n_inducing=16, learn_inducing=learn))
    other.load_state_dict(state)
    xq = torch.rand(2, 5, 3, dtype=torch.float64)
    for a, b in zip(model.predict(xq), other.predict(xq), strict=True):
        torch.testing.assert_close(a, b)


@pytest.mark.parametrize("kernel", ["rbf", "matern52", "rq"])
def test_the_direct_bound_is_gpytorchs_in_value_and_gradient(kernel):
    """The refits' objective, computed in plain torch, against GPyTorch's statement of it
    (InducingPointKernel + ExactMarginalLogLikelihood), every parameter's gradient included."""
    gen = torch.Generator().manual_seed(2)
    x, y, _ = _ripple(150, gen)
    gp = make_gp(
        kernel, 2, 3, noise_floor=1e-4, noise_init=0.05, outputscale_init=0.7, lengthscale_init=0.3
    )
    model = CollapsedSGPR(x, y, gp, torch.rand(2, 12, 3, generator=gen, dtype=torch.float64))
    mll = ExactMarginalLogLikelihood(gp.likelihood, model).train()
    params = [p for p in mll.parameters() if p.requires_grad]
    assert len(params) == 4 + (kernel == "rq")  # noise, outputscale, lengthscale, Z (, alpha)
    fast = gpytorch.settings.fast_computations(log_prob=True, solves=True)
    with fast:
        reference = mll(model(x), y)
    inducing = model.covar_module.inducing_points
    direct = collapsed_bound(gp.covar_module, noise(gp), inducing, x, y)
    torch.testing.assert_close(direct, reference, rtol=1e-10, atol=1e-12)
    for a, b in zip(
        torch.autograd.grad(direct.sum(), params),
        torch.autograd.grad(reference.sum(), params),
        strict=True,
    ):
        torch.testing.assert_close(a, b, rtol=1e-8, atol=1e-10)


def test_the_direct_and_the_gpytorch_bound_fit_the_same_model(monkeypatch):
    import egr_gp.models.sparse as sparse_module
    from egr_gp.models import sgpr

    gen = torch.Generator().manual_seed(3)
    x, y, _ = _ripple(300, gen)
    fitted = []
    for bound in ("direct", "gpytorch"):  # the refits' bound, and GPyTorch's statement of it
        monkeypatch.setattr(
            sparse_module, "fit_sgpr", functools.partial(sgpr.fit_sgpr, bound=bound)
        )
        cfg = SparseGPConfig(n_inducing=16, fit_every=0, fit_steps=6)
        model = SparseGPRewardModel(2, 3, cfg)
        model.observe(x, y)
        model.fit()
        fitted.append([p.detach().clone() for p in model.gp.parameters()] + [model.inducing])
    for a, b in zip(*fitted, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-8)
    start = SparseGPRewardModel(2, 3, SparseGPConfig(n_inducing=16)).inducing
    assert not torch.allclose(fitted[0][-1], start)  # it did fit


@pytest.mark.parametrize(("field", "value"), [("fit_threads", 0), ("fit_threads", -2)])
def test_bad_refit_settings_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"model.{field}"):
        SparseGPRewardModel(2, 3, SparseGPConfig(**{field: value}))
