"""The team GP's kernel (computed directly, against GPyTorch's own) and its features relative to a
base sum (against the features of the queries themselves)."""

from __future__ import annotations

import pytest
import torch

from egr_gp.models import team_features
from egr_gp.models.gp import sum_last
from egr_gp.models.team import TeamGPConfig, TeamGPRewardModel
from egr_gp.models.team_bound import TeamHypers
from egr_gp.models.team_features import features_around, summed_features


def _hypers(kernel, groups=2, dim=3, m=7, seed=0):
    gen = torch.Generator().manual_seed(seed)
    h = TeamHypers(
        kernel,
        groups,
        dim,
        torch.rand(groups, m, dim, generator=gen, dtype=torch.float64),
        noise_floor=1e-4,
        lengthscale_floor=1e-3,
    )
    ls = 0.1 + torch.rand(groups, 1, dim, generator=gen, dtype=torch.float64)
    h.covar_module.base_kernel.lengthscale = ls  # a different lengthscale per group and dim
    if kernel == "rq":
        h.covar_module.base_kernel.alpha = torch.tensor([[0.7], [2.5]], dtype=torch.float64)
    return h, gen


@pytest.mark.parametrize("kernel", ["rbf", "matern52", "rq"])
def test_the_direct_kernel_is_gpytorchs(kernel):
    h, gen = _hypers(kernel)
    x = torch.rand(2, 11, 3, generator=gen, dtype=torch.float64)
    x[:, 0] = h.inducing[:, 0]  # a zero distance
    base = h.covar_module.base_kernel
    torch.testing.assert_close(h.corr(x), base(h.inducing, x).to_dense(), rtol=1e-10, atol=1e-12)
    s = torch.rand(2, 5, 4, 3, generator=gen, dtype=torch.float64)
    ref = torch.stack([base(s[:, q], s[:, q]).to_dense() for q in range(5)], dim=1)
    torch.testing.assert_close(h.within(s), ref, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("kernel", ["rbf", "matern52", "rq"])
def test_the_sparse_models_direct_kernel_is_gpytorchs(kernel):
    from egr_gp.models import SparseGPConfig, SparseGPRewardModel

    model = SparseGPRewardModel(2, 3, SparseGPConfig(kernel=kernel, n_inducing=9))
    base = model.gp.covar_module.base_kernel
    base.lengthscale = torch.tensor([[[0.2, 0.7, 1.3]], [[0.9, 0.1, 0.4]]], dtype=torch.float64)
    x = torch.rand(2, 13, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(4))
    ref = base(model.inducing, x).to_dense()
    torch.testing.assert_close(model._corr(x), ref, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("kernel", ["rbf", "matern52", "rq"])
def test_the_direct_kernel_without_a_graph_is_the_graphs_to_the_bit(kernel):
    """cross_kernel under no_grad works in place; the numbers are those of the differentiable
    path, and with a graph the gradient still flows."""
    from egr_gp.models.gp import cross_kernel

    h, gen = _hypers(kernel)
    base = h.covar_module.base_kernel
    x = torch.rand(2, 300, 3, generator=gen, dtype=torch.float64)
    x[:, 0] = h.inducing[:, 0].detach()  # a zero distance (the clamp)
    with torch.no_grad():
        plain = cross_kernel(base, h.inducing, x)
    with_graph = cross_kernel(base, h.inducing, x.clone().requires_grad_(True))
    assert with_graph.requires_grad
    assert torch.equal(plain, with_graph.detach())
    assert plain.stride() == with_graph.stride()  # the products that read it sum in one order
    with_graph.sum().backward()
    assert base.raw_lengthscale.grad is not None and torch.isfinite(base.raw_lengthscale.grad).all()


@pytest.mark.parametrize("kernel", ["rbf", "matern52"])
def test_the_direct_kernel_has_finite_gradients_at_zero_distance(kernel):
    h, gen = _hypers(kernel)
    x = h.inducing.detach().clone()[:, :3].requires_grad_(True)  # at the inducing inputs
    (h.corr(x).sum() + h.within(x.unsqueeze(1)).sum()).backward()
    assert torch.isfinite(x.grad).all()
    assert torch.isfinite(h.inducing.grad).all()


def _queries(gen, g=2, c=6, r=5, j=4, d=3):
    """Base sums and queries that change a random subset of terms (states and weights)."""
    base = torch.rand(g, c, j, d, generator=gen, dtype=torch.float64)
    base_w = torch.ones(g, c, j, dtype=torch.float64)
    states = base.unsqueeze(2).expand(g, c, r, j, d).clone()
    weights = base_w.unsqueeze(2).expand(g, c, r, j).clone()
    moved = torch.rand(g, c, r, j, generator=gen) < 0.3
    states[moved] = torch.rand(int(moved.sum()), d, generator=gen, dtype=torch.float64)
    reweighted = torch.rand(g, c, r, j, generator=gen) < 0.2
    weights[reweighted] = torch.randint(0, 4, (int(reweighted.sum()),), generator=gen).double()
    states[0, 0, 0], weights[0, 0, 0] = base[0, 0], base_w[0, 0]  # a query equal to its base
    return base, base_w, states, weights


def test_features_around_a_base_are_those_of_the_queries():
    h, gen = _hypers("rbf")
    base, base_w, states, weights = _queries(gen)
    g, c, r, j, d = states.shape
    got = features_around(h, base, base_w, states, weights)[0]
    ref = summed_features(h, states.reshape(g, c * r, j, d), weights.reshape(g, c * r, j))
    torch.testing.assert_close(got, ref.reshape(g, -1, c, r), rtol=1e-10, atol=1e-12)
    unchanged = features_around(h, base, base_w, base.unsqueeze(2), base_w.unsqueeze(2))[0]
    torch.testing.assert_close(unchanged[..., 0], summed_features(h, base, base_w))


def _observed_model(gen, query_chunk):
    """A two-group team GP over 3-D states that has observed 40 steps of 4 terms."""
    cfg = TeamGPConfig(fit_every=0, reward_scale=1.0, query_chunk=query_chunk)
    model = TeamGPRewardModel(2, 3, cfg)
    x = torch.rand(2, 40, 4, 3, generator=gen, dtype=torch.float64)
    model.observe(x, torch.sin(3 * x[..., 0]).sum(-1))
    return model


def test_predict_around_is_predict_of_the_queries():
    gen = torch.Generator().manual_seed(3)
    model = _observed_model(gen, query_chunk=7)  # several blocks
    base, base_w, states, weights = _queries(gen)
    g, c, r, j, d = states.shape
    mean, std = model.predict_around(base, base_w, states, weights)
    ref_mean, ref_std = model.predict(states.reshape(g, c * r, j, d), weights.reshape(g, c * r, j))
    torch.testing.assert_close(mean, ref_mean.reshape(g, c, r), rtol=1e-9, atol=1e-10)
    torch.testing.assert_close(std, ref_std.reshape(g, c, r), rtol=1e-9, atol=1e-10)
    assert float(std.std()) > 0 and float(mean.std()) > 0  # the comparison is not of constants


def test_predict_at_named_bases_is_predict_of_the_queries():
    """Queries that each name their base (in any order, several per base, some bases none):
    predict_at equals predict of the queries themselves; a bad base_of is refused by name."""
    gen = torch.Generator().manual_seed(5)
    cfg = TeamGPConfig(fit_every=0, reward_scale=1.0, query_chunk=4)  # several blocks
    model = TeamGPRewardModel(2, 3, cfg)
    x = torch.rand(2, 40, 4, 3, generator=gen, dtype=torch.float64)
    model.observe(x, torch.sin(3 * x[..., 0]).sum(-1))
    base, base_w, states, weights = _queries(gen)
    g, c, r, j, d = states.shape
    q = 9
    base_of = torch.randint(0, c - 1, (g, q), generator=gen)  # base c - 1 is never named
    pick = torch.randint(0, r, (g, q), generator=gen)
    gi = torch.arange(g)[:, None]
    s_q, w_q = states[gi, base_of, pick], weights[gi, base_of, pick]  # [G, Q, J, D], [G, Q, J]
    mean, std = model.predict_at(base, base_w, s_q, w_q, base_of)
    ref_mean, ref_std = model.predict(s_q, w_q)
    torch.testing.assert_close(mean, ref_mean, rtol=1e-9, atol=1e-10)
    torch.testing.assert_close(std, ref_std, rtol=1e-9, atol=1e-10)
    assert float(std.std()) > 0 and float(mean.std()) > 0
    with pytest.raises(ValueError, match=r"base_of must index the 6 base sums"):
        model.predict_at(base, base_w, s_q, w_q, base_of + c)
    with pytest.raises(ValueError, match=r"base_of must be a long tensor of shape \(2, 9\)"):
        model.predict_at(base, base_w, s_q, w_q, base_of[:, :3])


@pytest.mark.parametrize("kernel", ["rbf", "matern52", "rq"])
def test_predict_swapped_is_predict_of_the_queries(kernel):
    """Queries that take each term from the base or from one alternative state per term (a count
    map's shifted counts), with any weights: predict_swapped's mean, std and prior std equal
    predict's and prior_std_at's of the queries spelled out; the caller's base terms give the
    same numbers (up to the order of the kernel's matrix product); a mis-shaped swap is
    refused by name."""
    gen = torch.Generator().manual_seed(8)
    cfg = TeamGPConfig(kernel=kernel, fit_every=0, reward_scale=1.0, query_chunk=10)
    model = TeamGPRewardModel(2, 3, cfg)  # query_chunk 10, R = 4: blocks of 2 bases
    x = torch.rand(2, 40, 5, 3, generator=gen, dtype=torch.float64)
    model.observe(x, torch.sin(3 * x[..., 0]).sum(-1))
    g, c, r, j, d = 2, 7, 4, 5, 3
    base = torch.rand(g, c, j, d, generator=gen, dtype=torch.float64)
    alt = torch.rand(g, c, j, d, generator=gen, dtype=torch.float64)
    swap = torch.rand(g, c, r, j, generator=gen) < 0.4
    swap[0, 0, 0] = False  # a query equal to its base
    weights = torch.randint(0, 4, (g, c, r, j), generator=gen).double()
    spelled = torch.where(swap.unsqueeze(-1), alt.unsqueeze(2), base.unsqueeze(2))
    mean, std, prior = model.predict_swapped(base, alt, swap, weights)
    flat_s, flat_w = spelled.reshape(g, c * r, j, d), weights.reshape(g, c * r, j)
    ref_mean, ref_std = model.predict(flat_s, flat_w)
    ref_prior = model.prior_std_at(flat_s, flat_w)
    for got, ref in ((mean, ref_mean), (std, ref_std), (prior, ref_prior)):
        torch.testing.assert_close(got, ref.reshape(g, c, r), rtol=1e-9, atol=1e-10)
        assert float(got.std()) > 0  # the comparison is not of constants
    terms = model.base_sums(base, torch.ones(g, c, j, dtype=torch.float64)).terms
    again = model.predict_swapped(base, alt, swap, weights, terms)
    for got, ref in zip(again, (mean, std, prior), strict=True):
        torch.testing.assert_close(got, ref, rtol=1e-12, atol=1e-13)
    alone = model.predict_swapped(base, alt, swap, weights, terms, std=False)
    assert alone[1] is None and alone[2] is None
    assert torch.equal(alone[0], again[0])  # the mean alone: the same numbers
    with pytest.raises(ValueError, match=r"swap must have shape \[G, c, R, J\] = \[2, 7, R, 5\]"):
        model.predict_swapped(base, alt, swap[..., :3], weights)
    with pytest.raises(ValueError, match="weights must have swap's shape"):
        model.predict_swapped(base, alt, swap, weights[:, :, :2])


@pytest.mark.parametrize("kernel", ["rbf", "matern52", "rq"])
def test_swapped_features_without_a_graph_are_the_graphs_to_the_bit(kernel):
    """swapped_features under no_grad (the team posterior's path) works in place; its numbers
    are those of the differentiable path."""
    h, gen = _hypers(kernel)
    g, c, r, j, d = 2, 6, 4, 5, 3
    base = torch.rand(g, c, j, d, generator=gen, dtype=torch.float64)
    alt = torch.rand(g, c, j, d, generator=gen, dtype=torch.float64)
    swap = torch.rand(g, c, r, j, generator=gen) < 0.4
    weights = torch.randint(0, 4, (g, c, r, j), generator=gen).double()
    with torch.no_grad():
        a, prior = team_features.swapped_features(h, base, alt, swap, weights)
    a_g, prior_g = team_features.swapped_features(
        h, base.clone().requires_grad_(True), alt, swap, weights
    )
    assert prior_g.requires_grad
    assert torch.equal(a, a_g.detach()) and torch.equal(prior, prior_g.detach())
    assert float(prior.std()) > 0


@pytest.mark.parametrize("kernel", ["rbf", "matern52", "rq"])
def test_the_base_row_table_gives_the_rows_per_entry_to_the_bit(kernel, monkeypatch):
    """features_at's base-side kernel rows from the table of every base term's row equal those
    computed per changed entry, bit for bit (so switching between them never moves a result)."""
    h, gen = _hypers(kernel)
    base, base_w, states, weights = _queries(gen, r=9)
    monkeypatch.setattr(team_features, "TABLE_FROM", float("inf"))  # per entry
    per_entry = features_around(h, base, base_w, states, weights)
    monkeypatch.setattr(team_features, "TABLE_FROM", 0.0)  # always the table
    table = features_around(h, base, base_w, states, weights)
    for x, y in zip(per_entry, table, strict=True):
        assert torch.equal(x, y)


def test_shared_base_sums_give_the_same_predictions_to_the_bit():
    """predict_around and predict_at with the caller's base sums (around_sums, base_sums) are
    the calls that compute their own."""
    gen = torch.Generator().manual_seed(5)
    model = _observed_model(gen, query_chunk=11)  # several blocks
    base, base_w, states, weights = _queries(gen)
    g, c, r, j, d = states.shape
    own = model.predict_around(base, base_w, states, weights)
    shared = model.predict_around(base, base_w, states, weights, model.around_sums(base, base_w, r))
    base_of = torch.randint(0, c, (g, 13), generator=gen)
    q_states, q_w = states[:, 0, :1].expand(g, 13, j, d), weights[:, 0, :1].expand(g, 13, j)
    own_at = model.predict_at(base, base_w, q_states, q_w, base_of)
    shared_at = model.predict_at(
        base, base_w, q_states, q_w, base_of, model.base_sums(base, base_w)
    )
    for x, y in zip((*own, *own_at), (*shared, *shared_at), strict=True):
        assert torch.equal(x, y)
    with pytest.raises(ValueError, match="around_sums"):
        model.predict_around(base, base_w, states, weights, model.around_sums(base, base_w, 1))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("d", [1, 2, 3, 4, 6, 8])
def test_sum_last_is_torch_sum_to_the_bit(d, dtype):
    gen = torch.Generator().manual_seed(d)
    x = torch.randn(3, 2000, 7, d, generator=gen, dtype=dtype) * 10 ** torch.randint(
        -3, 4, (3, 2000, 7, d), generator=gen
    ).to(dtype)
    assert torch.equal(sum_last(x), x.sum(-1))
    assert torch.equal(sum_last(x[..., ::2, :]), x[..., ::2, :].sum(-1))  # strided rows
