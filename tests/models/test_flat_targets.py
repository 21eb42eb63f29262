"""Constant targets (G = 0 while untrained rovers never meet at a POI) leave the GP's prior in
place: maximum likelihood on them would drive the outputscale to 0 and make the posterior
certain at inputs it has never seen. An agent with signal is fitted as before."""

from __future__ import annotations

import pytest
import torch

from egr_gp.models import ExactGPConfig, ExactGPRewardModel, SparseGPConfig, SparseGPRewardModel
from egr_gp.models.gp import flat_targets, outputscale


def _data(signal_agents: list[bool], n: int = 300, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(len(signal_agents), n, 3, generator=g)
    y = torch.zeros(len(signal_agents), n)
    for a, signal in enumerate(signal_agents):
        if signal:
            y[a] = torch.sin(6 * x[a, :, 0]) + 0.1 * torch.randn(n, generator=g)
    return x, y


MODELS = [
    (ExactGPRewardModel, ExactGPConfig(capacity=400, fit_every=0, fit_points=300)),
    (SparseGPRewardModel, SparseGPConfig(n_inducing=32, fit_every=0, fit_points=300)),
]


def test_flat_targets_are_found_per_agent():
    y = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 1e-3, 0.0], [5e8, 5e8, 5e8]])
    assert flat_targets(y).tolist() == [True, True, False, True]


@pytest.mark.parametrize(("cls", "cfg"), MODELS, ids=["exact", "sparse"])
def test_a_flat_agent_keeps_its_prior_and_an_informative_one_is_fitted(cls, cfg):
    x, y = _data([False, True])
    model = cls(2, 3, cfg)
    prior = outputscale(model.memory.gp if cls is SparseGPRewardModel else model.gp).clone()
    model.observe(x, y)
    model.fit()
    gp = model.memory.gp if cls is SparseGPRewardModel else model.gp
    fitted = outputscale(gp).detach()
    assert fitted[0] == prior[0]  # flat: untouched
    assert fitted[1] != prior[1]  # signal: fitted
    # the flat agent stays uncertain away from its data (its prior), so optimism can rank there
    far = torch.full((2, 1, 3), 3.0)  # outside the unit cube where the data lie
    _, std = model.predict(far)
    assert float(std[0, 0]) > 0.9 * float(model.prior_std()[0])  # (shared reward scale)


@pytest.mark.parametrize(("cls", "cfg"), MODELS, ids=["exact", "sparse"])
def test_fitting_flat_targets_collapses_the_outputscale(cls, cfg):
    """What the default guards against, with model.fit_flat_targets=true."""
    x, y = _data([False, False])
    cfg = type(cfg)(**{**cfg.__dict__, "fit_flat_targets": True})
    model = cls(2, 3, cfg)
    prior_std = model.prior_std().clone()
    model.observe(x, y)
    model.fit()
    gp = model.memory.gp if cls is SparseGPRewardModel else model.gp
    assert float(outputscale(gp).detach().max()) < 1e-3
    _, std = model.predict(torch.full((2, 1, 3), 3.0))
    assert float(std.max()) < 0.2 * float(prior_std.min())
