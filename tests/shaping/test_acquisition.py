"""BoTorch's conventions on the reward models: batched-model X layout, joint posteriors equal to
BoTorch's own SingleTaskGP, noise and transforms, gradients, UCB, and optimize_acqf."""

from __future__ import annotations

import copy

import pytest
import torch
from botorch.acquisition.analytic import UpperConfidenceBound
from botorch.acquisition.objective import ScalarizedPosteriorTransform
from botorch.models import SingleTaskGP
from botorch.optim import optimize_acqf
from gpytorch.means import ZeroMean

from egr_gp.models import (
    ExactGPConfig,
    ExactGPRewardModel,
    NeuralRewardModel,
    SparseGPConfig,
    SparseGPRewardModel,
)
from egr_gp.shaping import ShapingConfig, model_estimates
from egr_gp.shaping.acquisition import (
    OptimisticUCB,
    RewardModelAdapter,
    agent_acquisition,
    optimistic_value,
)
from egr_gp.shaping.features import FeatureConfig

A, D = 3, 2


def _fitted(make="exact", n=80, fit=True):
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(A, n, D, generator=gen, dtype=torch.float64)
    y = 2.0 * (torch.sin(6 * x[..., 0]) + x[..., 1]) + 0.3 * torch.randn(
        A, n, generator=gen, dtype=torch.float64
    )
    model = {
        "exact": lambda: ExactGPRewardModel(A, D),
        "sparse": lambda: SparseGPRewardModel(A, D, SparseGPConfig(n_inducing=16)),
        "neural": lambda: NeuralRewardModel(A, D),
    }[make]()
    model.observe(x, y)
    if fit:
        model.fit()
    return model


def _botorch_twin(model: ExactGPRewardModel) -> SingleTaskGP:
    """BoTorch's batched SingleTaskGP on the same data with the same hyperparameters."""
    twin = SingleTaskGP(
        model.x,
        (model.y / model.y_scale).unsqueeze(-1),
        likelihood=copy.deepcopy(model.gp.likelihood),
        covar_module=copy.deepcopy(model.gp.covar_module),
        mean_module=ZeroMean(batch_shape=torch.Size([A])),
        outcome_transform=None,
    )
    return twin.eval()


@pytest.mark.parametrize("n, fit", [(80, True), (6, False)])  # fitted; few points, wide posterior
def test_posteriors_equal_botorchs_batched_single_task_gp_with_q_by_q_covariances(n, fit):
    model = _fitted("exact", n, fit)
    twin = _botorch_twin(model)
    X = torch.rand(5, A, 4, D, dtype=torch.float64)  # [b, A, q, D]: BoTorch's layout
    ours, theirs = RewardModelAdapter(model).posterior(X), twin.posterior(X)
    s = model.y_scale
    torch.testing.assert_close(ours.mean, theirs.mean * s, atol=1e-8, rtol=1e-6)
    cov_ours = ours.distribution.covariance_matrix
    cov_theirs = theirs.distribution.covariance_matrix * s**2
    torch.testing.assert_close(cov_ours, cov_theirs, atol=1e-8, rtol=1e-5)
    if not fit:  # correlated points: the covariances are joint, not diagonal
        off = cov_ours - torch.diag_embed(cov_ours.diagonal(dim1=-2, dim2=-1))
        assert off.abs().max() > 0.05 * cov_ours.diagonal(dim1=-2, dim2=-1).max()
    noisy = RewardModelAdapter(model).posterior(X, observation_noise=True)
    noisy_theirs = twin.posterior(X, observation_noise=True)
    torch.testing.assert_close(noisy.variance, noisy_theirs.variance * s**2, atol=1e-8, rtol=1e-5)


def test_agent_dimension_follows_botorch_and_other_layouts_are_refused():
    model = _fitted()
    adapter = RewardModelAdapter(model)
    assert adapter.batch_shape == torch.Size([A])
    assert adapter.posterior(torch.rand(5, A, 1, D, dtype=torch.float64)).mean.shape == (5, A, 1, 1)
    with pytest.raises(ValueError, match=r"\[\.\.\., A, q, D\] with A = 3"):
        adapter.posterior(torch.rand(A, 5, 1, D, dtype=torch.float64))  # agents first: refused
    with pytest.raises(ValueError, match="A = 3"):
        adapter.posterior(torch.rand(6, 1, D, dtype=torch.float64))  # no silent split over agents
    plain = adapter.posterior(torch.rand(7, D, dtype=torch.float64))  # [q, D]: every agent
    assert plain.mean.shape == (A, 7, 1)
    one = RewardModelAdapter(model, agent=2)
    x = torch.rand(4, 3, D, dtype=torch.float64)
    torch.testing.assert_close(
        one.posterior(x).mean, adapter.posterior(x.unsqueeze(-3).expand(4, A, 3, D)).mean[:, 2]
    )


def test_posterior_transform_is_applied_and_gradients_reach_x():
    model = _fitted("sparse")
    adapter = RewardModelAdapter(model)
    X = torch.rand(2, A, 3, D, dtype=torch.float64)
    doubled = adapter.posterior(
        X,
        posterior_transform=ScalarizedPosteriorTransform(torch.tensor([2.0], dtype=torch.float64)),
    )
    torch.testing.assert_close(doubled.mean.squeeze(-1), 2 * adapter.posterior(X).mean.squeeze(-1))
    Xg = X.clone().requires_grad_(True)
    acq = OptimisticUCB(RewardModelAdapter(model, agent=0), alpha=1.0, std_range=(0.0, 1e9))
    acq(Xg[:, 0, :1]).sum().backward()
    assert torch.isfinite(Xg.grad).all() and Xg.grad.abs().sum() > 0


@pytest.mark.parametrize("make", ["exact", "sparse"])
def test_optimistic_ucb_is_botorchs_ucb_without_clipping_and_clips_with(make):
    model = _fitted(make)
    one = RewardModelAdapter(model, agent=1)
    X = torch.rand(30, 1, D, dtype=torch.float64)
    ours = OptimisticUCB(one, alpha=1.5, std_range=(0.0, 1e9))(X)
    theirs = UpperConfidenceBound(one, beta=1.5**2)(X)
    torch.testing.assert_close(ours, theirs)
    mean, std = model.predict(X.squeeze(-2).expand(A, 30, D))
    torch.testing.assert_close(
        OptimisticUCB(one, alpha=1.5)(X), mean[1] + 1.5 * std[1].clamp(0.4, 1.2)
    )


@pytest.mark.parametrize("std_range", [(0.4, 1.2), (0.0, 10.0)])  # the paper's clip, and none
@pytest.mark.parametrize("make", ["exact", "sparse"])
def test_optimize_acqf_reaches_the_best_of_2000_random_points(make, std_range):
    model = _fitted(make)
    bounds = torch.stack([torch.zeros(D), torch.ones(D)]).double()
    for agent in range(A):
        acq = agent_acquisition(model, agent, alpha=1.0, std_range=std_range)
        torch.manual_seed(agent)
        _, best = optimize_acqf(acq, bounds=bounds, q=1, num_restarts=8, raw_samples=256)
        random = torch.rand(
            2000, 1, D, generator=torch.Generator().manual_seed(9), dtype=torch.float64
        )
        assert float(best) >= float(acq(random).max()) - 1e-9


def test_the_training_path_gives_the_botorch_acquisitions_values():
    """model_estimates (fast predict, no gradients) = OptimisticUCB on the adapter."""
    model = SparseGPRewardModel(4, 3, SparseGPConfig(n_inducing=16))
    gen = torch.Generator().manual_seed(1)
    model.observe(
        torch.rand(4, 60, 3, generator=gen, dtype=torch.float64),
        torch.rand(4, 60, generator=gen, dtype=torch.float64),
    )
    positions = torch.rand(2, 4, 2, generator=gen) * 30
    cfg = ShapingConfig(alpha=1.0, std_range=[0.1, 0.5], std_units="reward_scale")
    g_minus, g_plus, _ = model_estimates(
        model, cfg, FeatureConfig(), positions, None, world=(30.0, 30.0), max_partners=3
    )
    from egr_gp.shaping.features import counterfactual_features

    _, _, x_plus = counterfactual_features(FeatureConfig(), positions, None, 3, world=(30.0, 30.0))
    X = x_plus.permute(0, 2, 1, 3).reshape(6, 4, 1, 3).double()  # [B K, A, 1, D]
    acq = OptimisticUCB(
        RewardModelAdapter(model),
        1.0,
        std_range=(0.1, 0.5),
        prior_std=model.prior_std(),
        std_unit=model.reward_scale,
    )
    values = acq(X).reshape(2, 3, 4).permute(0, 2, 1)
    torch.testing.assert_close(g_plus, values)


def test_std_units_reward_scale_scales_the_clip_range():
    mean = torch.zeros(2, 4, dtype=torch.float64)
    std = torch.tensor([0.01, 0.05, 0.2, 1.0], dtype=torch.float64).expand(2, 4)
    torch.testing.assert_close(optimistic_value(mean, std, 1.0), std.clamp(0.4, 1.2))
    scaled = optimistic_value(mean, std, 1.0, std_unit=0.1)
    torch.testing.assert_close(scaled, std.clamp(0.04, 0.12))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"alpha": float("inf")}, "alpha must be a finite number >= 0"),
        ({"alpha": float("nan")}, "alpha must be a finite number >= 0"),
        ({"alpha": -0.5}, "alpha must be a finite number >= 0"),
        ({"std_range": (1.2, 0.4)}, r"std_range must be \(lo, hi\) with lo <= hi"),
        ({"std_range": (0.4, float("inf"))}, "std_range hi must be a finite number >= 0"),
        ({"std_range": (-0.1, 0.4)}, "std_range lo must be a finite number >= 0"),
        ({"std_range": (0.4,)}, r"std_range must be \(lo, hi\), two numbers"),
        ({"std_unit": 0.0}, "std_unit must be a finite number > 0"),
        ({"std_unit": float("nan")}, "std_unit must be a finite number > 0"),
        ({"std_unit": float("inf")}, "std_unit must be a finite number > 0"),
    ],
    ids=[
        "alpha-inf",
        "alpha-nan",
        "alpha-negative",
        "std_range-lo>hi",
        "std_range-hi-inf",
        "std_range-lo-negative",
        "std_range-one-number",
        "std_unit-0",
        "std_unit-nan",
        "std_unit-inf",
    ],
)
def test_agent_acquisition_and_optimistic_ucb_refuse_bad_settings(kwargs, match):
    model = _fitted(fit=False)
    with pytest.raises(ValueError, match=match):
        agent_acquisition(model, 0, **kwargs)
    with pytest.raises(ValueError, match=match):
        OptimisticUCB(RewardModelAdapter(model, agent=0), **{"alpha": 1.0, **kwargs})


@pytest.mark.parametrize("agent", [1.5, True, -1, A, "0", None])
def test_agent_must_be_an_int_in_range(agent):
    model = _fitted(fit=False)
    with pytest.raises(ValueError, match=r"agent must be an int in \[0, 3\)"):
        agent_acquisition(model, agent)
    if agent is not None:
        with pytest.raises(ValueError, match=r"agent must be an int in \[0, 3\) or None"):
            RewardModelAdapter(model, agent)


def test_the_adapter_refuses_a_bool_agent_and_a_non_model():
    model = _fitted(fit=False)
    with pytest.raises(ValueError, match=r"agent must be an int in \[0, 3\) or None, got True"):
        RewardModelAdapter(model, True)  # the second positional argument is the agent
    with pytest.raises(ValueError, match="model must be a RewardModel"):
        RewardModelAdapter(True)
    assert RewardModelAdapter(model, torch.tensor(1).item()).agent == 1


@pytest.mark.parametrize("make", ["exact", "sparse", "neural"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_adapter_posterior_refuses_non_finite_x(make, bad):
    adapter = RewardModelAdapter(_fitted(make, fit=False))
    X = torch.rand(2, A, 3, D, dtype=torch.float64)
    X[1, 2, 0, 1] = bad
    with pytest.raises(ValueError, match="X must be finite"):
        adapter.posterior(X)


def test_adapter_posterior_refuses_an_empty_q_dimension():
    model = _fitted(fit=False)
    with pytest.raises(ValueError, match="q >= 1"):
        RewardModelAdapter(model).posterior(torch.rand(2, A, 0, D, dtype=torch.float64))
    with pytest.raises(ValueError, match="q >= 1"):
        RewardModelAdapter(model, agent=1).posterior(torch.rand(0, D, dtype=torch.float64))


def test_adapter_refuses_a_reward_scale_whose_square_overflows():
    model = ExactGPRewardModel(A, D, ExactGPConfig(reward_scale=1e200, fit_every=0))
    x = torch.rand(A, 20, D, dtype=torch.float64)
    model.observe(x, 1e200 * (1 + x[..., 0]))
    assert torch.isfinite(model.predict(x)[0]).all()  # predictions are fine at this scale
    with pytest.raises(ValueError, match="overflows float64 for this model's reward_scale"):
        RewardModelAdapter(model).posterior(x[:, :2].unsqueeze(0))
