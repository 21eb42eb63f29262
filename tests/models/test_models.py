"""Reward models: closed-form posteriors, bounded memory, robustness, independence, optimism."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egr_gp.models import (
    ExactGPConfig,
    ExactGPRewardModel,
    NeuralConfig,
    NeuralRewardModel,
    SparseGPConfig,
    SparseGPRewardModel,
)
from egr_gp.models.gp import noise, outputscale

A, D = 3, 2


def _data(n=60, seed=0, scale=1.0):
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(A, n, D, generator=gen, dtype=torch.float64)
    y = scale * (torch.sin(6 * x[..., 0]) + x[..., 1]) + 0.05 * scale * torch.randn(
        A, n, generator=gen, dtype=torch.float64
    )
    return x, y


def _closed_form(model: ExactGPRewardModel, xq: torch.Tensor):
    """Textbook GP posterior in numpy with the model's hyperparameters (RBF, ARD)."""
    ls = model.gp.covar_module.base_kernel.lengthscale.detach().numpy()[:, 0, :]  # [A, D]
    s2 = outputscale(model.gp).detach().numpy()
    sn2 = noise(model.gp).detach().numpy()
    means, stds = [], []
    for a in range(A):
        X, Y, Q = (
            model.x[a].numpy() / ls[a],
            model.y[a].numpy() / model.y_scale,
            xq[a].numpy() / ls[a],
        )

        def k(p, q, s2a=s2[a]):
            return s2a * np.exp(-0.5 * ((p[:, None, :] - q[None, :, :]) ** 2).sum(-1))

        kxx = k(X, X) + sn2[a] * np.eye(len(X))
        kqx = k(Q, X)
        mean = kqx @ np.linalg.solve(kxx, Y)
        var = s2[a] - np.einsum("ij,ji->i", kqx, np.linalg.solve(kxx, kqx.T))
        means.append(mean * model.y_scale)
        stds.append(np.sqrt(np.maximum(var, 0)) * model.y_scale)
    return torch.tensor(np.array(means)), torch.tensor(np.array(stds))


def test_exact_posterior_equals_closed_form_and_gpytorch():
    model = ExactGPRewardModel(A, D, ExactGPConfig(capacity=80, fit_steps=30))
    x, y = _data(100)
    model.observe(x, y)
    model.fit()  # hyperparameters now differ per agent and from the initial ones
    xq = torch.rand(A, 25, D, dtype=torch.float64)
    mean, std = model.predict(xq)
    cf_mean, cf_std = _closed_form(model, xq)
    torch.testing.assert_close(mean, cf_mean, atol=1e-5, rtol=0)
    torch.testing.assert_close(std, cf_std, atol=1e-5, rtol=0)
    g_mean, g_std = model.gpytorch_posterior(xq)
    torch.testing.assert_close(mean, g_mean, atol=1e-6, rtol=0)
    torch.testing.assert_close(std, g_std, atol=1e-6, rtol=0)


def test_std_shrinks_at_data_and_returns_to_prior_far_away():
    model = ExactGPRewardModel(A, D, ExactGPConfig(noise_init=1e-3))
    x, y = _data(40)
    prior = outputscale(model.gp).sqrt()[:, None]
    _, std0 = model.predict(x)
    torch.testing.assert_close(std0, prior.expand_as(std0).double())
    model.observe(x, y)
    _, std_at = model.predict(x)
    assert (std_at <= 2 * noise(model.gp).sqrt()[:, None]).all()  # at most ~ the noise std
    far = torch.full((A, 5, D), 8.0, dtype=torch.float64)
    _, std_far = model.predict(far)
    torch.testing.assert_close(std_far, prior.expand_as(std_far).double(), atol=1e-6, rtol=0)


@pytest.mark.parametrize("policy", ["window", "reservoir"])
def test_memory_is_bounded(policy):
    model = ExactGPRewardModel(A, D, ExactGPConfig(capacity=50, memory_policy=policy))
    for i in range(30):
        x = torch.rand(A, 40, D, dtype=torch.float64)
        model.observe(x, torch.full((A, 40), float(i), dtype=torch.float64))
    assert model.n_held == 50 and model.n_seen == 1200
    if policy == "window":
        assert (model.y >= 28).all() and (model.y == 29).sum() == A * 40  # the latest 50 points
    else:  # a uniform sample of batches 0..29: mean ~ 14.5, and old batches survive
        assert 9 < model.y.mean().item() < 20 and (model.y < 10).any()


def test_sparse_with_inducing_points_at_the_data_matches_exact():
    x, y = _data(25)
    exact = ExactGPRewardModel(A, D)
    sparse = SparseGPRewardModel(A, D, inducing=x)
    exact.observe(x, y)
    sparse.observe(x, y)
    xq = torch.rand(A, 20, D, dtype=torch.float64)
    for a, b in zip(exact.predict(xq), sparse.predict(xq), strict=True):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=0)


def test_sparse_memory_does_not_grow_and_refit_keeps_confidence():
    model = SparseGPRewardModel(A, D, SparseGPConfig(n_inducing=32, fit_capacity=100, fit_steps=5))
    sizes = []
    for i in range(20):
        model.observe(*_data(200, seed=i))
        sizes.append((model.S.numel(), model.r.numel(), model.memory.n_held))
    assert len(set(sizes[5:])) == 1 and sizes[-1] == (A * 32 * 32, A * 32, 100)
    xq = torch.rand(A, 10, D, dtype=torch.float64)
    mean_before, std_before = model.predict(xq)
    model.fit()
    mean_after, std_after = model.predict(xq)
    assert (std_after < 0.5 * outputscale(model.gp).sqrt()[:, None] * model.y_scale).all()
    truth = torch.sin(6 * xq[..., 0]) + xq[..., 1]
    assert (mean_after - truth).abs().mean() < 0.15


def test_agents_are_independent():
    x, y = _data(50)
    x2, y2 = x.clone(), y.clone()
    x2[1] = torch.rand(50, D, dtype=torch.float64)
    y2[1] = 10 * torch.randn(50, dtype=torch.float64)
    xq = torch.rand(A, 15, D, dtype=torch.float64)
    for make in (
        lambda: ExactGPRewardModel(A, D, ExactGPConfig(fit_steps=10, reward_scale=1.0)),
        lambda: SparseGPRewardModel(
            A, D, SparseGPConfig(n_inducing=16, fit_steps=10, reward_scale=1.0)
        ),
        lambda: NeuralRewardModel(A, D),
    ):
        m1, m2 = make(), make()
        m1.observe(x, y)
        m2.observe(x2, y2)
        m1.fit()
        m2.fit()
        p1, p2 = m1.predict(xq), m2.predict(xq)
        for a in (0, 2):
            torch.testing.assert_close(p1[0][a], p2[0][a])
            torch.testing.assert_close(p1[1][a], p2[1][a])
        assert not torch.allclose(p1[0][1], p2[0][1])


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
@pytest.mark.parametrize("make", ["exact", "sparse"])
def test_degenerate_data_does_not_crash(scale, make):
    model = (
        ExactGPRewardModel(A, D, ExactGPConfig(fit_steps=10))
        if make == "exact"
        else SparseGPRewardModel(A, D, SparseGPConfig(n_inducing=16, fit_steps=10))
    )
    dup = torch.full((A, 50, D), 0.5, dtype=torch.float64)  # 50 copies of one input
    model.observe(dup, torch.full((A, 50), 3.0 * scale, dtype=torch.float64))  # constant target
    model.observe(*_data(30, scale=scale))
    model.fit()
    mean, std = model.predict(torch.rand(A, 20, D, dtype=torch.float64))
    assert torch.isfinite(mean).all() and torch.isfinite(std).all() and (std >= 0).all()
    at_dup, _ = model.predict(torch.full((A, 1, D), 0.5, dtype=torch.float64))
    assert (at_dup - 3.0 * scale).abs().max() < 0.3 * scale


@pytest.mark.parametrize("make", [ExactGPRewardModel, SparseGPRewardModel, NeuralRewardModel])
def test_non_finite_targets_and_bad_shapes_are_refused(make):
    model = make(A, D)
    x, y = _data(10)
    y[0, 3] = float("nan")
    with pytest.raises(ValueError, match="y must be finite"):
        model.observe(x, y)
    with pytest.raises(ValueError, match=r"x must have shape \[A, S, D\]"):
        model.observe(x[:, :, :1], y)
    with pytest.raises(ValueError, match=r"y must have shape \[A, S\]"):
        model.observe(x, y[:, :5])


def test_neural_baseline_learns_online_and_has_no_std():
    model = NeuralRewardModel(A, D, NeuralConfig(lr=1e-2, steps_per_observe=20))
    xq, _ = _data(200, seed=99)
    truth = torch.sin(6 * xq[..., 0]) + xq[..., 1]
    before = (model.predict(xq)[0] - truth).square().mean()
    for i in range(30):
        model.observe(*_data(200, seed=i))
    mean, std = model.predict(xq)
    assert (mean - truth).square().mean() < 0.5 * before
    assert (std == 0).all() and not model.has_uncertainty


def test_bad_model_config():
    with pytest.raises(ValueError, match="model.kernel must be one of"):
        ExactGPRewardModel(A, D, ExactGPConfig(kernel="linear"))
    with pytest.raises(ValueError, match="model.memory_policy must be one of"):
        ExactGPRewardModel(A, D, ExactGPConfig(memory_policy="lru"))
    with pytest.raises(ValueError, match="model.capacity must be >= 1"):
        ExactGPRewardModel(A, D, ExactGPConfig(capacity=0))


@pytest.mark.parametrize("kernel", ["rbf", "matern52", "rq"])
def test_kernels_fit_and_predict(kernel):
    model = ExactGPRewardModel(A, D, ExactGPConfig(kernel=kernel, fit_steps=10))
    model.observe(*_data(40))
    model.fit()
    g_mean, g_std = model.gpytorch_posterior(xq := torch.rand(A, 5, D, dtype=torch.float64))
    mean, std = model.predict(xq)
    torch.testing.assert_close(mean, g_mean, atol=1e-6, rtol=0)
    torch.testing.assert_close(std, g_std, atol=1e-6, rtol=0)


@pytest.mark.parametrize(
    "make",
    [
        lambda: ExactGPRewardModel(A, D, ExactGPConfig(query_chunk=7)),
        lambda: SparseGPRewardModel(A, D, SparseGPConfig(n_inducing=16, query_chunk=7)),
        lambda: NeuralRewardModel(A, D),
    ],
    ids=["exact", "sparse", "neural"],
)
@pytest.mark.parametrize("observed", [False, True])
def test_predict_mean_is_predicts_mean_to_the_bit(make, observed):
    """The mean alone (what z_{-i} and z need; several query chunks) is predict's mean, bit for
    bit, before and after data."""
    model = make()
    if observed:
        model.observe(*_data(40))
    xq = torch.rand(A, 30, D, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    mean = model.predict_mean(xq)
    assert torch.equal(mean, model.predict(xq)[0])
    if observed:
        assert float(mean.std()) > 0  # not a constant prior mean
