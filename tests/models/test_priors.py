"""Hyperparameter priors (``model.priors``) of the sparse and team GPs: the densities against
scipy's, the sparse refit's objective the bound plus the log prior per point (per agent), the
priors pulling a fit where they point, and the settings that cannot carry them refused."""

from __future__ import annotations

import math

import pytest
import torch
from scipy import stats

from egr_gp.models import SparseGPConfig, SparseGPRewardModel
from egr_gp.models.gp import make_gp, noise
from egr_gp.models.priors import log_prior, register_priors
from egr_gp.models.sgpr import DirectSGPR, collapsed_bound


def _gp(priors: str, dim: int = 3, outputscale: float = 0.7):
    gp = make_gp(
        "rbf",
        2,
        dim,
        noise_floor=1e-4,
        noise_init=0.05,
        outputscale_init=outputscale,
        lengthscale_init=0.3,
    ).double()
    register_priors(gp.covar_module, gp.likelihood, priors, dim, outputscale)
    ls = torch.tensor([[[0.2, 0.5, 1.5]], [[0.9, 0.1, 0.4]]], dtype=torch.float64)
    gp.covar_module.base_kernel.lengthscale = ls
    gp.covar_module.outputscale = torch.tensor([0.5, 2.0], dtype=torch.float64)
    gp.likelihood.noise = torch.tensor([[0.02], [0.3]], dtype=torch.float64)
    return gp, ls, torch.tensor([0.5, 2.0]), torch.tensor([0.02, 0.3])


def test_gamma_and_botorch_densities_are_scipys_per_agent():
    gp, ls, out, nz = _gp("gamma")
    want = [
        stats.gamma(3.0, scale=1 / 6.0).logpdf(ls[a].numpy()).sum()
        + stats.gamma(2.0, scale=0.7 / 2.0).logpdf(out[a].item())
        + stats.gamma(1.1, scale=1 / 0.05).logpdf(nz[a].item())
        for a in range(2)
    ]
    got = log_prior(gp.covar_module, 2) + log_prior(gp.likelihood, 2)
    torch.testing.assert_close(got, torch.tensor(want, dtype=torch.float64), rtol=1e-7, atol=1e-9)
    gp, ls, out, nz = _gp("botorch")
    mu = math.sqrt(2) + 0.5 * math.log(3)
    want = [
        stats.lognorm(math.sqrt(3), scale=math.exp(mu)).logpdf(ls[a].numpy()).sum()
        + stats.lognorm(1.0, scale=math.exp(-4.0)).logpdf(nz[a].item())
        for a in range(2)
    ]  # no outputscale prior
    got = log_prior(gp.covar_module, 2) + log_prior(gp.likelihood, 2)
    torch.testing.assert_close(got, torch.tensor(want, dtype=torch.float64), rtol=1e-7, atol=1e-9)
    gp, *_ = _gp("none")
    assert (log_prior(gp.covar_module, 2) == 0).all() and log_prior(gp.likelihood, 2).shape == (2,)


def test_the_sparse_refit_objective_is_the_bound_plus_the_log_prior_per_point():
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(2, 50, 3, generator=gen, dtype=torch.float64)
    y = torch.sin(5 * x[..., 0]) + 0.1 * torch.randn(2, 50, generator=gen, dtype=torch.float64)
    z = torch.rand(2, 8, 3, generator=gen, dtype=torch.float64)
    gp, *_ = _gp("gamma")
    loss = DirectSGPR(x, y, gp, z).compute_custom_loss(None)
    bound = collapsed_bound(gp.covar_module, noise(gp), z, x, y)
    prior = log_prior(gp.covar_module, 2) + log_prior(gp.likelihood, 2)
    torch.testing.assert_close(loss, -(bound + prior / 50))
    assert (prior.abs() > 1e-3).all()  # the comparison sees the prior
    plain, *_ = _gp("none")
    torch.testing.assert_close(DirectSGPR(x, y, plain, z).compute_custom_loss(None), -bound)


def test_priors_hold_the_fit_where_ml_drifts_to_long_lengthscales_and_large_outputscales():
    """Targets that depend on x0 only: maximum likelihood sends the other lengthscales past 40
    and the outputscale past 3 (the fits paper/NOTES.md reports); Gamma(3, 6) holds every
    lengthscale near 1 and the outputscale below 1; BoTorch's LogNormal lies between."""
    gen = torch.Generator().manual_seed(1)
    x = torch.rand(2, 300, 3, generator=gen, dtype=torch.float64)
    y = 0.2 * x[..., 0] + 0.05 * torch.randn(2, 300, generator=gen, dtype=torch.float64)
    fitted = {}
    for priors in ("none", "gamma", "botorch"):
        cfg = SparseGPConfig(n_inducing=16, fit_every=0, fit_steps=30, priors=priors)
        model = SparseGPRewardModel(2, 3, cfg)
        model.observe(x, y)
        model.fit()
        k = model.gp.covar_module
        fitted[priors] = (k.base_kernel.lengthscale.detach()[:, 0, 1:], k.outputscale.detach())
    (ls, out), (ls_g, out_g), (ls_b, _) = fitted["none"], fitted["gamma"], fitted["botorch"]
    assert (ls > 40).all() and (out > 3).all()
    assert (ls_g < 1.5).all() and (out_g < 1).all()
    assert (ls_g < ls_b).all() and (ls_b < 10).all()


@pytest.mark.parametrize(
    "kw",
    [
        {"priors": "flat"},
    ],
)
def test_priors_the_refit_cannot_carry_are_refused_by_name(kw):
    with pytest.raises(ValueError, match="model.priors"):
        SparseGPRewardModel(2, 3, SparseGPConfig(**kw))
