"""The additive team GP against closed forms: the exact GP (N = 1, inducing inputs at the data),
the exact additive-kernel GP (N > 1), the collapsed bound, recovery of an additive target, and
independent groups."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from egr_gp.models.team import TeamGPConfig, TeamGPRewardModel, validate_team_config
from egr_gp.models.team_bound import collapsed_bound

LS, S2, NOISE = 0.3, 1.0, 0.05
FIXED = TeamGPConfig(
    fit_every=0, reward_scale=1.0, lengthscale_init=LS, outputscale_init=S2, noise_init=NOISE
)


@pytest.fixture(autouse=True)
def _one_thread():
    """Small linear algebra: one thread is faster, and much faster on a busy machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _k(a, b):
    """numpy RBF ``[..., n, m]`` with the fixed hyperparameters."""
    return S2 * np.exp(-0.5 * ((a[..., :, None, :] - b[..., None, :, :]) ** 2).sum(-1) / LS**2)


def _sum_kernel(a, b):
    """cov of sums: ``a [n, N, D]``, ``b [m, J, D]`` -> ``sum_ij k(a_i, b_j)`` ``[n, m]``."""
    return (
        _k(a.reshape(-1, a.shape[-1]), b.reshape(-1, b.shape[-1]))
        .reshape(a.shape[0], a.shape[1], b.shape[0], b.shape[1])
        .sum((1, 3))
    )


def _exact(x, y, q):
    """The exact additive GP's posterior mean and std of the sums ``q``."""
    k = _sum_kernel(x, x) + NOISE * np.eye(len(x))
    ks = _sum_kernel(q, x)
    mean = ks @ np.linalg.solve(k, y)
    var = np.diag(_sum_kernel(q, q)) - np.einsum("ij,ji->i", ks, np.linalg.solve(k, ks.T))
    return mean, np.sqrt(var)


def _data(groups, n, terms, dim, seed=0):
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(groups, n, terms, dim, generator=gen, dtype=torch.float64)
    y = torch.sin(4 * x[..., 0]).mul(x[..., -1]).sum(-1)
    return x, y + 0.05 * torch.randn(groups, n, generator=gen, dtype=torch.float64)


def test_one_term_with_inducing_inputs_at_the_data_is_the_exact_gp():
    x, y = _data(2, 12, 1, 2)
    model = TeamGPRewardModel(2, 2, FIXED, inducing=x[:, :, 0])
    model.observe(x, y)
    q = torch.rand(2, 5, 1, 2, dtype=torch.float64)
    mean, std = model.predict(q)
    for g in range(2):
        m, s = _exact(x[g].numpy(), y[g].numpy(), q[g].numpy())
        np.testing.assert_allclose(mean[g].numpy(), m, atol=1e-6)
        np.testing.assert_allclose(std[g].numpy(), s, atol=1e-6)


def test_sums_of_terms_are_the_exact_additive_kernel_gp_when_the_inducing_grid_is_dense():
    x, y = _data(2, 40, 3, 2)
    grid = torch.stack(torch.meshgrid(*[torch.linspace(0, 1, 12)] * 2, indexing="ij"), -1)
    model = TeamGPRewardModel(2, 2, FIXED, inducing=grid.reshape(-1, 2).double())
    model.observe(x[:, :25], y[:, :25])
    model.observe(x[:, 25:], y[:, 25:])  # streaming: two batches are one
    q = torch.rand(2, 6, 4, 2, dtype=torch.float64)  # sums of 4 terms (not 3: any set of states)
    mean, std = model.predict(q)
    for g in range(2):
        m, s = _exact(x[g].numpy(), y[g].numpy(), q[g].numpy())
        np.testing.assert_allclose(mean[g].numpy(), m, atol=1e-4)
        np.testing.assert_allclose(std[g].numpy(), s, atol=1e-4)
    # a term's weight is its multiplicity: w = 2 is the term twice; a 0 drops it
    doubled = torch.cat([q[:, :, :1], q], dim=2)
    weights = torch.tensor([2.0, 1.0, 1.0, 0.0]).expand(2, 6, 4)
    dropped = doubled[:, :, :4]
    torch.testing.assert_close(model.predict(q, weights), model.predict(dropped))


def test_without_data_the_prediction_is_the_prior_of_the_sum():
    model = TeamGPRewardModel(1, 2, FIXED)
    q = torch.rand(1, 3, 4, 2, dtype=torch.float64)
    mean, std = model.predict(q)
    assert torch.equal(mean, torch.zeros(1, 3))
    prior = np.sqrt(np.diag(_sum_kernel(q[0].numpy(), q[0].numpy())))
    np.testing.assert_allclose(std[0].numpy(), prior, rtol=1e-10)
    torch.testing.assert_close(model.prior_std_at(q), std)


def test_the_collapsed_bound_is_titsias_closed_form():
    """log N(y; 0, Q + s I) - tr(K - Q) / (2 s), Q the Nystrom approximation of the sum kernel;
    with the inducing inputs at the data and N = 1 it is the exact log marginal likelihood."""
    x, y = _data(1, 15, 3, 2)
    u = torch.rand(1, 6, 2, dtype=torch.float64)
    model = TeamGPRewardModel(1, 2, FIXED, inducing=u)
    xn, yn, un = x[0].numpy(), y[0].numpy(), u[0].numpy()
    a = _k(un, xn.reshape(-1, 2)).reshape(6, 15, 3).sum(-1)  # [M, n]
    kuu = _k(un, un) + 1e-6 * S2 * np.eye(6)
    q = a.T @ np.linalg.solve(kuu, a)
    cov = q + NOISE * np.eye(15)
    logn = -0.5 * (15 * math.log(2 * math.pi) + np.linalg.slogdet(cov)[1])
    logn -= 0.5 * yn @ np.linalg.solve(cov, yn)
    want = logn - np.trace(_sum_kernel(xn, xn) - q) / (2 * NOISE)
    got = collapsed_bound(model.hypers, x, y)
    np.testing.assert_allclose(got.detach().numpy(), [want], rtol=1e-6)
    # U at the data, N = 1: no trace term, the exact marginal likelihood
    x1 = x[:, :, :1]
    exact = TeamGPRewardModel(1, 2, FIXED, inducing=x1[:, :, 0])
    cov = _k(x1[0, :, 0].numpy(), x1[0, :, 0].numpy()) + NOISE * np.eye(15)
    logml = -0.5 * (15 * math.log(2 * math.pi) + np.linalg.slogdet(cov)[1])
    logml -= 0.5 * yn @ np.linalg.solve(cov, yn)
    np.testing.assert_allclose(collapsed_bound(exact.hypers, x1, y).detach(), [logml], rtol=1e-4)


def test_an_additive_target_is_recovered_term_by_term():
    """G = sum_i h(s_i): after a refit of the hyperparameters (and inducing inputs) f is h."""
    gen = torch.Generator().manual_seed(1)
    x = torch.rand(1, 300, 4, 1, generator=gen, dtype=torch.float64)
    h = lambda s: torch.sin(6 * s[..., 0])  # noqa: E731
    y = h(x).sum(-1) + 0.02 * torch.randn(1, 300, generator=gen, dtype=torch.float64)
    cfg = TeamGPConfig(fit_every=1, fit_steps=40, n_inducing=12, fit_points=300)
    model = TeamGPRewardModel(1, 1, cfg)
    model.observe(x, y)  # the schedule refits after this call
    assert model.n_fits == 1
    grid = torch.linspace(0.05, 0.95, 19, dtype=torch.float64).reshape(1, 19, 1)
    f, std = model.predict_f(grid)
    err = f[0] - h(grid)[0]
    assert float(err.abs().max()) < 0.1 and float(std.max()) < 0.1  # sin's range is 2
    assert float(model.noise_variance()[0]) < 0.01  # the fitted noise finds the 0.02 noise level


@pytest.mark.parametrize("optimizer", ["lbfgs", "adam"])
def test_groups_do_not_interact(optimizer):
    """Group 1 of a two-group model is a one-group model with group 1's seed and data, through
    observe, the reservoir, the refit and the prediction."""
    x, y = _data(2, 60, 3, 2, seed=4)
    y[0] *= 50  # another reward scale in the other group
    cfg = TeamGPConfig(
        fit_every=0,
        fit_steps=15,
        fit_optimizer=optimizer,
        fit_capacity=40,
        fit_points=30,
        n_inducing=16,
    )
    both = TeamGPRewardModel(2, 2, cfg, seeds=[5, 7])
    one = TeamGPRewardModel(1, 2, cfg, seeds=[7])
    for lo in (0, 30):
        both.observe(x[:, lo : lo + 30], y[:, lo : lo + 30])
        one.observe(x[1:, lo : lo + 30], y[1:, lo : lo + 30])
    assert torch.equal(both.x_held[1], one.x_held[0])
    both.fit()
    one.fit()
    q = torch.rand(2, 7, 3, 2, dtype=torch.float64)
    (mb, sb), (mo, so) = both.predict(q), one.predict(q[1:])
    torch.testing.assert_close(mb[1:], mo, atol=1e-8, rtol=1e-8)
    torch.testing.assert_close(sb[1:], so, atol=1e-8, rtol=1e-8)
    assert float(both.y_scale[0]) > 10 * float(both.y_scale[1])


def test_a_group_with_flat_targets_keeps_its_hyperparameters():
    x, y = _data(2, 30, 2, 2)
    y[0] = 0.0
    model = TeamGPRewardModel(2, 2, TeamGPConfig(fit_every=0, fit_steps=10, n_inducing=8))
    before = model.hypers.covar_module.outputscale.detach().clone()
    model.fit()  # nothing held: no-op
    model.observe(x, y)
    model.fit()
    after = model.hypers.covar_module.outputscale.detach()
    assert after[0] == before[0] and after[1] != before[1]


@pytest.mark.parametrize("priors", ["botorch", "gamma"])
def test_priors_enter_the_objective(priors):
    from gpytorch.priors import GammaPrior

    cfg = TeamGPConfig(fit_every=0, fit_steps=5, priors=priors, outputscale_init=0.5)
    model = TeamGPRewardModel(2, 3, cfg)
    lp = model.hypers.log_prior()
    assert lp.shape == (2,) and bool(torch.isfinite(lp).all()) and bool((lp != 0).all())
    if priors == "gamma":  # Gamma(3, 6) per lengthscale, Gamma(2, 2 / 0.5), Gamma(1.1, 0.05)
        want = 3 * GammaPrior(3.0, 6.0).log_prob(torch.tensor(0.2))
        want += GammaPrior(2.0, 4.0).log_prob(torch.tensor(0.5))
        want += GammaPrior(1.1, 0.05).log_prob(torch.tensor(0.01))
        torch.testing.assert_close(lp, want.double().expand(2), rtol=1e-5, atol=1e-6)
    assert float(TeamGPRewardModel(2, 3, FIXED).hypers.log_prior().abs().max()) == 0.0
    x, y = _data(2, 20, 2, 3)
    model.observe(x, y)
    model.fit()  # fits with the prior (no error)


def test_state_dict_round_trip_continues_exactly():
    x, y = _data(2, 50, 3, 2)
    cfg = TeamGPConfig(fit_every=2, fit_steps=5, fit_capacity=20, n_inducing=8)
    model = TeamGPRewardModel(2, 2, cfg)
    model.observe(x[:, :20], y[:, :20])
    model.observe(x[:, 20:30], y[:, 20:30])  # refits
    state = model.state_dict()
    torch.save(state, buf := __import__("io").BytesIO())
    buf.seek(0)
    copy = TeamGPRewardModel(2, 2, cfg)
    copy.load_state_dict(torch.load(buf, weights_only=True))
    for m in (model, copy):
        m.observe(x[:, 30:], y[:, 30:])
    q = torch.rand(2, 4, 3, 2, dtype=torch.float64)
    assert torch.equal(model.x_held, copy.x_held) and copy.n_fits == model.n_fits == 1
    torch.testing.assert_close(model.predict(q), copy.predict(q), rtol=0, atol=0)


def test_bad_arguments_name_the_field():
    for field, value in (("priors", "flat"), ("n_inducing", 0), ("fit_capacity", 0)):
        with pytest.raises(ValueError, match=f"model.{field} must"):
            validate_team_config(TeamGPConfig(**{field: value}))
    model = TeamGPRewardModel(2, 2, FIXED)
    with pytest.raises(ValueError, match=r"states must have shape \[G, \.\.\., D\]"):
        model.observe(torch.zeros(3, 4, 2, 2), torch.zeros(3, 4))
    with pytest.raises(ValueError, match=r"g must have shape \[G, n\]"):
        model.observe(torch.zeros(2, 4, 2, 2), torch.zeros(2, 5))
    with pytest.raises(ValueError, match="g must be finite"):
        model.observe(torch.zeros(2, 4, 2, 2), torch.full((2, 4), float("nan")))
    model.observe(torch.zeros(2, 4, 2, 2), torch.zeros(2, 4))
    with pytest.raises(ValueError, match="N = 2 rovers"):
        model.observe(torch.zeros(2, 4, 3, 2), torch.zeros(2, 4))
    with pytest.raises(ValueError, match=r"mask must have shape \(2, 4, 3\) \(the states"):
        model.predict(torch.zeros(2, 4, 3, 2), torch.ones(2, 4, 2))
    with pytest.raises(ValueError, match="seeds must have one seed per group"):
        TeamGPRewardModel(2, 2, FIXED, seeds=[1])
