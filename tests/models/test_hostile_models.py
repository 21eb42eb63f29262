"""Hostile inputs to the reward models: rewards near the float64 limit, empty observations."""

from __future__ import annotations

import copy
import itertools

import pytest
import torch

from egr_gp.models import (
    ExactGPConfig,
    ExactGPRewardModel,
    NeuralRewardModel,
    SparseGPConfig,
    SparseGPRewardModel,
)


@pytest.mark.parametrize("scale", [1e200, 1e-200])
@pytest.mark.parametrize("make", ["exact", "sparse"])
def test_gps_with_extreme_reward_scales_keep_finite_calibrated_means(make, scale):
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(2, 80, 3, generator=gen, dtype=torch.float64)
    y = scale * (1.0 + x[..., 0])
    model = (
        ExactGPRewardModel(2, 3)
        if make == "exact"
        else SparseGPRewardModel(2, 3, SparseGPConfig(n_inducing=16))
    )
    model.observe(x, y)
    model.fit()
    mean, std = model.predict(x[:, :10])
    assert torch.isfinite(mean).all() and torch.isfinite(std).all()
    assert ((mean / scale - (1.0 + x[:, :10, 0])).abs() < 0.2).all()
    assert 0.5 < model.reward_scale / scale < 2.5


@pytest.mark.parametrize("make", [ExactGPRewardModel, SparseGPRewardModel, NeuralRewardModel])
def test_observing_no_points_changes_nothing(make):
    model = make(2, 3)
    before = model.predict(torch.full((2, 4, 3), 0.5, dtype=torch.float64))
    model.observe(torch.zeros(2, 0, 3, dtype=torch.float64), torch.zeros(2, 0, dtype=torch.float64))
    after = model.predict(torch.full((2, 4, 3), 0.5, dtype=torch.float64))
    assert model.n_seen == 0
    for a, b in zip(before, after, strict=True):
        torch.testing.assert_close(a, b)


def test_the_neural_baseline_refuses_targets_beyond_float32():
    model = NeuralRewardModel(1, 2)
    with pytest.raises(ValueError, match="trains in float32"):
        model.observe(
            torch.rand(1, 5, 2, dtype=torch.float64), torch.full((1, 5), 1e200, dtype=torch.float64)
        )


def _make(kind, n_agents=2, dim=3, **cfg):
    if kind == "exact":
        return ExactGPRewardModel(n_agents, dim, ExactGPConfig(**cfg))
    if kind == "sparse":
        return SparseGPRewardModel(n_agents, dim, SparseGPConfig(n_inducing=8, **cfg))
    return NeuralRewardModel(n_agents, dim)


def _observed(kind, n_agents=2, dim=3, **cfg):
    model = _make(kind, n_agents, dim, **cfg)
    gen = torch.Generator().manual_seed(0)
    model.observe(
        torch.rand(n_agents, 12, dim, generator=gen, dtype=torch.float64),
        torch.rand(n_agents, 12, generator=gen, dtype=torch.float64),
    )
    return model


@pytest.mark.parametrize("kind", ["exact", "sparse"])
def test_gps_take_1e150_targets_given_as_lists(kind):
    """A list of +-1e150 is float64, not torch's default float32 (where it is inf); fits at such
    scales: test_gps_with_extreme_reward_scales_keep_finite_calibrated_means."""
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(2, 30, 3, generator=gen, dtype=torch.float64)
    sign = torch.tensor([1.0, -1.0], dtype=torch.float64)[:, None]  # agent 1: -1e150
    y = sign * (1.0 + x[..., 0])
    big = _make(kind, fit_every=0, reward_scale=1e150)
    big.observe(x.tolist(), (1e150 * y).tolist())
    unit = _make(kind, fit_every=0, reward_scale=1.0)
    unit.observe(x, y)
    q = torch.rand(2, 10, 3, generator=gen, dtype=torch.float64)
    mean, std = big.predict(q.tolist())
    unit_mean, unit_std = unit.predict(q)
    assert (mean.sign() == unit_mean.sign()).all()  # -1e150 stays negative
    torch.testing.assert_close(mean / 1e150, unit_mean)
    torch.testing.assert_close(std / 1e150, unit_std)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_neural_baseline_says_why_it_refuses_1e150(sign):
    model = NeuralRewardModel(1, 2)
    with pytest.raises(ValueError, match=r"beyond the neural baseline's float32 range \(\|y\| <="):
        model.observe([[[0.1, 0.2]] * 3], [[sign * 1e150] * 3])


@pytest.mark.parametrize("kind", ["exact", "sparse", "neural"])
def test_float32_overflow_is_named_not_just_called_non_finite(kind):
    model = _make(kind, 1, 2)
    y = torch.tensor([[1e150] * 3], dtype=torch.float32)  # inf
    with pytest.raises(ValueError, match="float32 tensor holds .* pass float64 rewards"):
        model.observe(torch.rand(1, 3, 2), y)


@pytest.mark.parametrize("kind", ["exact", "sparse"])
def test_variances_of_a_scale_whose_square_overflows_are_inf_not_an_overflow_error(kind):
    model = _make(kind, reward_scale=1e200, fit_every=0)
    x = torch.rand(2, 10, 3, dtype=torch.float64)
    model.observe(x, 1e200 * (1.0 + x[..., 0]))
    assert torch.isfinite(model.predict(x)[0]).all()
    assert model.stats()["noise_mean"] == float("inf")  # Python's ** raised OverflowError
    assert torch.isinf(model.noise_variance()).all()


KINDS = ["exact", "sparse", "neural"]


@pytest.mark.parametrize("source, target", list(itertools.permutations(KINDS, 2)))
def test_load_state_dict_of_another_model_kind_is_refused_naming_it(source, target):
    model = _observed(target)
    before = model.predict(torch.full((2, 4, 3), 0.5, dtype=torch.float64))
    with pytest.raises(
        ValueError, match=f"state_dict is a {source} reward model's, not a {target}"
    ):
        model.load_state_dict(_observed(source).state_dict())
    after = model.predict(torch.full((2, 4, 3), 0.5, dtype=torch.float64))
    for a, b in zip(before, after, strict=True):
        torch.testing.assert_close(a, b)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(
    "other, match",
    [((3, 3), "the agent count differs"), ((2, 4), "the feature dim differs")],
)
def test_load_state_dict_of_another_agent_count_or_dim_is_refused(kind, other, match):
    model = _observed(kind)
    state = _observed(kind, *other).state_dict()
    with pytest.raises(ValueError, match=match):
        model.load_state_dict(state)
    assert model.n_seen == 12  # nothing loaded


def test_load_state_dict_of_another_kernel_or_a_non_dict_is_refused():
    model = _observed("exact")
    with pytest.raises(ValueError, match="state_dict gp is another configuration's"):
        model.load_state_dict(_observed("exact", kernel="rq").state_dict())
    with pytest.raises(ValueError, match="state_dict must be a dict"):
        model.load_state_dict([1, 2])
    with pytest.raises(ValueError, match="state_dict is no sparse reward model's: it lacks"):
        _observed("sparse").load_state_dict({"S": torch.zeros(2, 8, 8)})


@pytest.mark.parametrize("kind", KINDS)
def test_load_state_dict_of_the_same_shape_still_loads(kind):
    model, other = _observed(kind), _make(kind)
    other.load_state_dict(model.state_dict())
    x = torch.rand(2, 5, 3, dtype=torch.float64)
    for a, b in zip(model.predict(x), other.predict(x), strict=True):
        torch.testing.assert_close(a, b)


def _team(n_groups=2, dim=3):
    from egr_gp.models import TeamGPConfig, TeamGPRewardModel

    model = TeamGPRewardModel(
        n_groups, dim, TeamGPConfig(n_inducing=8, fit_every=1, fit_steps=3, fit_capacity=20)
    )
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(n_groups, 12, 3, dim, generator=gen, dtype=torch.float64)
    model.observe(x, torch.rand(n_groups, 12, generator=gen, dtype=torch.float64))
    return model


def _set(state, path, value):
    """``state`` with ``state[path[0]][path[1]]... = value`` (a copy along the path)."""
    state = dict(state)
    head, *rest = path
    state[head] = _set(state[head], rest, value) if rest else value
    return state


NAN, INF = float("nan"), float("inf")
CRAFTED = [
    # (kind, key path, how: a callable of the stored value, the message)
    ("exact", ["x"], lambda v: v.fill_(NAN), "state_dict x must be finite"),
    ("exact", ["y"], lambda v: v.fill_(INF), "state_dict y must be finite"),
    ("exact", ["y"], lambda v: v[:, :3], r"state_dict y must be \[A, S\]|dimension 1: 3 != 12"),
    (
        "exact",
        ["gp", "covar_module.base_kernel.raw_lengthscale"],
        lambda v: v.fill_(NAN),
        r"state_dict gp\['covar_module.base_kernel.raw_lengthscale'\] must be finite",
    ),
    ("exact", ["y_scale"], lambda v: NAN, "state_dict y_scale must be finite and > 0, got nan"),
    ("exact", ["y_scale"], lambda v: -1.0, "state_dict y_scale must be finite and > 0"),
    ("exact", ["n_seen"], lambda v: -5, r"state_dict n_seen must be an integer >= 0, got -5"),
    ("exact", ["n_seen"], lambda v: 3, "n_seen must be at least the 12 points held, got 3"),
    ("exact", ["observe_calls"], lambda v: 1.5, "state_dict observe_calls must be an integer"),
    ("exact", ["generator"], lambda v: v[:10], "state_dict generator must be a generator state"),
    ("sparse", ["S"], lambda v: v[:, :4, :4], "state_dict S must be"),
    ("sparse", ["S"], lambda v: v.fill_(NAN), "state_dict S must be finite"),
    ("sparse", ["r"], lambda v: v.fill_(-INF), "state_dict r must be finite"),
    ("sparse", ["inducing"], lambda v: v[:, :4], "state_dict inducing must be"),
    ("sparse", ["inducing"], lambda v: v.fill_(INF), "state_dict inducing must be finite"),
    ("sparse", ["memory", "x"], lambda v: v.fill_(NAN), "state_dict x must be finite"),
    ("sparse", ["n_seen"], lambda v: -5, "state_dict n_seen must be an integer >= 0, got -5"),
    (
        "neural",
        ["net", "weights.0"],
        lambda v: v.fill_(NAN),
        "state_dict net weights.0 must be finite",
    ),
    ("neural", ["n_seen"], lambda v: -5, "state_dict n_seen must be an integer >= 0, got -5"),
    (
        "neural",
        ["optimizer", "state", 0, "exp_avg"],
        lambda v: v[:1],
        r"optimizer\['state'\]\[0\]\['exp_avg'\] must have the parameter's shape \(2, 3, 32\)",
    ),
    (
        "neural",
        ["optimizer", "state", 1, "exp_avg_sq"],
        lambda v: v.fill_(-1.0),
        r"optimizer\['state'\]\[1\]\['exp_avg_sq'\] must be >= 0",
    ),
    (
        "neural",
        ["optimizer", "state", 2, "exp_avg"],
        lambda v: v.fill_(INF),
        r"state_dict optimizer\['state'\]\[2\]\['exp_avg'\] must be finite",
    ),
    ("neural", ["generator"], lambda v: torch.zeros(3), "generator must be a generator state"),
    ("team", ["S"], lambda v: v[:, :4, :4], r"state_dict S must be a \[2, 8, 8\] tensor"),
    ("team", ["S"], lambda v: v.fill_(NAN), "state_dict S must be finite"),
    ("team", ["r"], lambda v: v.fill_(INF), "state_dict r must be finite"),
    ("team", ["y_scale"], lambda v: v.fill_(0.0), "state_dict y_scale must be finite and > 0"),
    ("team", ["y_scale"], lambda v: v[:1], r"state_dict y_scale must be a \[2\] tensor"),
    ("team", ["x_held"], lambda v: v[..., :2], r"state_dict x_held must be a \[2, \*, \*, 3\]"),
    ("team", ["x_held"], lambda v: v.fill_(NAN), "state_dict x_held must be finite"),
    ("team", ["y_held"], lambda v: v[:, :5], r"state_dict y_held must be a \[2, 12\] tensor"),
    ("team", ["y_held"], lambda v: None, r"state_dict y_held must be a \[2, 12\] tensor"),
    ("team", ["hypers", "inducing"], lambda v: v[:, :4], r"state_dict hypers\['inducing'\] has"),
    (
        "team",
        ["hypers", "inducing"],
        lambda v: v.fill_(NAN),
        r"state_dict hypers\['inducing'\] must be finite",
    ),
    ("team", ["n_seen"], lambda v: -5, "state_dict n_seen must be an integer >= 0, got -5"),
    ("team", ["n_seen"], lambda v: 4, "n_seen must be at least the 12 steps held, got 4"),
    ("team", ["n_fits"], lambda v: -1, "state_dict n_fits must be an integer >= 0, got -1"),
    ("team", ["observe_calls"], lambda v: True, "observe_calls must be an integer >= 0"),
    ("team", ["generators"], lambda v: v[:1], "generators must list 2 generator states"),
]


@pytest.mark.parametrize(
    "kind, path, craft, message",
    CRAFTED,
    ids=[f"{c[0]}-{'.'.join(map(str, c[1]))}" for c in CRAFTED],
)
def test_crafted_model_states_are_refused_naming_the_key_and_nothing_is_loaded(
    kind, path, craft, message
):
    """Wrong shapes, NaN or inf tensors and negative counts loaded and crashed training later
    (in a Cholesky) or went unnoticed."""
    model = _team() if kind == "team" else _observed(kind)
    fresh = _team() if kind == "team" else _observed(kind)
    state = copy.deepcopy(model.state_dict())
    value = state
    for key in path:
        value = value[key]
    crafted = _set(state, path, craft(value.clone() if isinstance(value, torch.Tensor) else value))
    before = copy.deepcopy(fresh.state_dict())
    with pytest.raises(ValueError, match=message):
        fresh.load_state_dict(crafted)
    after = fresh.state_dict()  # nothing of the crafted state was loaded
    assert torch.equal(
        torch.cat([t.flatten().double() for t in _tensors(after)]),
        torch.cat([t.flatten().double() for t in _tensors(before)]),
    )
    fresh.load_state_dict(model.state_dict())  # the state as saved still loads


def _tensors(value):
    if isinstance(value, torch.Tensor):
        return [value]
    if isinstance(value, dict):
        return [t for v in value.values() for t in _tensors(v)]
    if isinstance(value, (list, tuple)):
        return [t for v in value for t in _tensors(v)]
    return [torch.tensor(float(value))] if isinstance(value, (int, float)) else []
