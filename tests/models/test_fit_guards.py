"""Fits that would leave the GP unusable: lengthscales below the floor (a discrete count feature
drove one to 6e-12 in a paper run, and its kernel matrix stopped being positive definite), and a
fit whose kernel cannot be factored, which is rolled back rather than ending the run; the thread
settings every fit runs under."""

from __future__ import annotations

import logging

import pytest
import torch
from linear_operator.utils.errors import NotPSDError
from threadpoolctl import threadpool_info, threadpool_limits

import egr_gp.models.exact as exact_module
import egr_gp.models.gp as gp_module
import egr_gp.models.sgpr as sgpr_module
import egr_gp.models.sparse as sparse_module
from egr_gp.models import ExactGPConfig, ExactGPRewardModel, SparseGPConfig, SparseGPRewardModel
from egr_gp.models.gp import noise, outputscale


def _discrete_step_data(n: int = 400, seed: int = 0):
    """A count-like feature with 4 levels, the target a step in it: maximum likelihood wants the
    lengthscale of that dimension as short as it may be."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(2, n, 3, generator=g)
    x[..., 2] = torch.randint(1, 5, (2, n), generator=g) / 12
    y = (x[..., 2] > 2.5 / 12).double() + 0.01 * torch.randn(2, n, generator=g, dtype=torch.float64)
    return x.double(), y


def _gp(model):
    return model.memory.gp if isinstance(model, SparseGPRewardModel) else model.gp


@pytest.mark.parametrize(
    "model",
    [
        lambda: ExactGPRewardModel(2, 3, ExactGPConfig(capacity=400, fit_every=0, fit_points=400)),
        lambda: SparseGPRewardModel(2, 3, SparseGPConfig(n_inducing=32, fit_every=0)),
    ],
    ids=["exact", "sparse"],
)
def test_lengthscales_stay_above_the_floor(model):
    m = model()
    x, y = _discrete_step_data()
    m.observe(x, y)
    m.fit()
    ls = _gp(m).covar_module.base_kernel.lengthscale.detach()
    assert float(ls.min()) >= m.config.lengthscale_floor - 1e-12
    mean, std = m.predict(x[:, :50])
    assert torch.isfinite(mean).all() and torch.isfinite(std).all()


def test_a_lengthscale_floor_above_the_initial_lengthscale_is_refused():
    with pytest.raises(ValueError, match="lengthscale_floor"):
        ExactGPRewardModel(2, 3, ExactGPConfig(lengthscale_floor=0.5, lengthscale_init=0.2))


@pytest.mark.parametrize("kind", ["exact", "sparse"])
def test_a_fit_that_breaks_the_kernel_is_rolled_back(kind, monkeypatch, caplog):
    """A fit that 'succeeds' with a NaN noise (standing in for any unusable optimum) leaves the
    model as it was before the fit, with a warning, and the run goes on."""
    if kind == "exact":
        m = ExactGPRewardModel(2, 3, ExactGPConfig(capacity=300, fit_every=0))
        module, name = exact_module, "fit_exact_mll"
    else:
        m = SparseGPRewardModel(2, 3, SparseGPConfig(n_inducing=16, fit_every=0))
        module, name = sparse_module, "fit_sgpr"
    x, y = _discrete_step_data(300)
    m.observe(x, y)
    m.fit()  # a good fit first
    before_mean, before_std = m.predict(x[:, :20])
    before = (noise(_gp(m)).detach().clone(), outputscale(_gp(m)).detach().clone())
    real = getattr(module, name)

    def broken(gp, *args, **kwargs):
        out = real(gp, *args, **kwargs)
        with torch.no_grad():
            gp.likelihood.noise_covar.raw_noise.fill_(float("nan"))
        return out

    monkeypatch.setattr(module, name, broken)
    with caplog.at_level(logging.WARNING):
        m.fit()
    assert "not positive definite" in caplog.text
    torch.testing.assert_close(noise(_gp(m)).detach(), before[0])
    torch.testing.assert_close(outputscale(_gp(m)).detach(), before[1])
    mean, std = m.predict(x[:, :20])
    torch.testing.assert_close(mean, before_mean)
    torch.testing.assert_close(std, before_std)


def _blas_threads() -> int:
    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")


@pytest.mark.parametrize("kind", ["exact", "sparse"])
@pytest.mark.parametrize("fit_threads", [1, None])
def test_fits_run_single_threaded_and_give_the_threads_back(kind, fit_threads, monkeypatch):
    """SciPy's L-BFGS-B against OpenBLAS threads, and torch's OpenMP threads on shared cores,
    made a refit 3-10x slower here: a fit runs with ``fit_threads`` torch threads and one BLAS
    thread, and the process has its own settings back afterwards (None: untouched)."""
    seen = []
    real = gp_module.fit_gpytorch_mll

    def spy(mll, **kwargs):
        seen.append((torch.get_num_threads(), _blas_threads()))
        return real(mll, **kwargs)

    monkeypatch.setattr(gp_module, "fit_gpytorch_mll", spy)
    if kind == "exact":
        cfg = ExactGPConfig(capacity=200, fit_every=0, fit_steps=2, fit_threads=fit_threads)
        m = ExactGPRewardModel(2, 3, cfg)
    else:
        cfg = SparseGPConfig(n_inducing=8, fit_every=0, fit_steps=2, fit_threads=fit_threads)
        m = SparseGPRewardModel(2, 3, cfg)
    m.observe(*_discrete_step_data(200))
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with threadpool_limits(limits=2, user_api="blas"):
            outside = (torch.get_num_threads(), _blas_threads())
            m.fit()
            after = (torch.get_num_threads(), _blas_threads())
    finally:
        torch.set_num_threads(before)
    assert seen == ([(1, 1)] if fit_threads == 1 else [outside])
    assert after == outside


def test_a_direct_bound_that_cannot_be_factored_fails_the_fit_not_the_run(monkeypatch, caplog):
    """The direct bound raises GPyTorch's NotPSDError, the one BoTorch retries and then reports
    as a failed fit: the previous hyperparameters stay and the run goes on."""
    calls = []

    def not_psd(*args):
        calls.append(1)
        raise NotPSDError("not positive definite")

    m = SparseGPRewardModel(2, 3, SparseGPConfig(n_inducing=8, fit_every=0, fit_steps=3))
    m.observe(*_discrete_step_data(200))
    before = [p.detach().clone() for p in _gp(m).parameters()] + [m.inducing.clone()]
    monkeypatch.setattr(sgpr_module, "collapsed_bound", not_psd)
    with caplog.at_level(logging.WARNING):
        m.fit()
    assert calls and "SGPR fit failed" in caplog.text
    for a, b in zip([*_gp(m).parameters(), m.inducing], before, strict=True):
        torch.testing.assert_close(a.detach(), b)
    mean, std = m.predict(torch.rand(2, 5, 3, dtype=torch.float64))
    assert torch.isfinite(mean).all() and torch.isfinite(std).all()
