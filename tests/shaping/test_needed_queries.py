"""reward.plus_queries=needed: only the z_{+n} Algorithm 1 reads are queried, and Algorithm 1
returns what it returns with every estimate (against computing all of them)."""

from __future__ import annotations

import pytest
import torch

from egr_gp.shaping.needed_queries import needed_plus_estimates
from egr_gp.shaping.stepping_stones import ShapingConfig, algorithm1

R, A, K, D = 40, 5, 6, 3


def _features(seed=0):
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(R, A, D, generator=gen, dtype=torch.float64)
    x_minus = x - 0.2 * torch.rand(R, A, D, generator=gen, dtype=torch.float64)
    steps = torch.rand(R, A, K, D, generator=gen, dtype=torch.float64)
    x_plus = x[:, :, None] + 0.3 * steps.cumsum(2)
    g = 2 * torch.rand(R, generator=gen, dtype=torch.float64)
    return g, x, x_minus, x_plus


class _Closed:
    """A closed-form 'posterior' per agent (mean and std smooth in the features), counting the
    queries it answers."""

    def __init__(self, alpha=0.8, uncertain=True):
        self.alpha, self.uncertain, self.queries = alpha, uncertain, 0
        self.w = torch.linspace(0.5, 2.0, A, dtype=torch.float64)[:, None]

    def __call__(self, q):  # q [A, Q, D]
        self.queries += q.shape[0] * q.shape[1]
        mean = 3 * torch.sin(self.w * q.sum(-1))
        if not self.uncertain:
            return mean, mean, None
        std = 0.1 + torch.cos(q[..., 0] * 5) ** 2
        return mean, mean + self.alpha * std, std


def _every(est, g, x, x_minus, x_plus, estimated_g, stones):
    """Every estimate, anchored and masked as ModelCounterfactuals does with plus_queries=all."""
    queries = torch.cat([x_minus[:, :, None], x[:, :, None], x_plus], 2).transpose(0, 1)
    m, o, s = est(queries.reshape(A, -1, x.shape[-1]))
    m, o = (v.reshape(A, R, K + 2).transpose(0, 1) for v in (m, o))
    s = None if s is None else s.reshape(A, R, K + 2).transpose(0, 1)[..., 2:]
    g_minus, g_plus = m[..., 0], o[..., 2:]
    if estimated_g:
        g_minus = g[:, None] - (m[..., 1] - g_minus)
        g_plus = g[:, None, None] + (g_plus - m[..., 1:2])
    if stones is not None:
        g_plus = torch.where(stones[..., None], g_plus, float("-inf"))
    return g_minus, g_plus, s


@pytest.mark.parametrize("estimated_g", [False, True])
@pytest.mark.parametrize("threshold", [0.0, 0.35])
@pytest.mark.parametrize("stones_on", [False, True])
@pytest.mark.parametrize("uncertain", [True, False])
def test_algorithm1_returns_the_same_with_only_the_needed_queries(
    estimated_g, threshold, stones_on, uncertain
):
    g, x, x_minus, x_plus = _features()
    stones = (x[..., 0] > 0.3) if stones_on else None
    every = _Closed(uncertain=uncertain)
    g_minus, g_plus, s = _every(every, g, x, x_minus, x_plus, estimated_g, stones)
    want = algorithm1(g, g_minus, g_plus, s, threshold)
    needed = _Closed(uncertain=uncertain)
    est = needed_plus_estimates(
        needed,
        g,
        x,
        x_minus,
        x_plus,
        estimated_g=estimated_g,
        stones=stones,
        threshold=threshold,
    )
    got = algorithm1(g, est.g_minus, est.g_plus, est.std, threshold)
    assert torch.equal(got.reward, want.reward) and torch.equal(got.partners, want.partners)
    torch.testing.assert_close(est.g_minus, g_minus, rtol=0, atol=0)
    # the queried entries are every estimate's; the others are the fills
    at = est.plus_at
    torch.testing.assert_close(est.g_plus[at], g_plus[at], rtol=0, atol=0)
    assert bool(torch.isneginf(est.g_plus[~at]).all()) and bool(est.g_plus_mean[~at].isnan().all())
    if uncertain:
        torch.testing.assert_close(est.std[at], s[at], rtol=0, atol=0)
        assert bool((est.std[~at] == 0).all())
    else:
        assert est.std is None
    # what Algorithm 1 read was queried: n = K where the stones are on (its early return holds
    # elsewhere whatever the estimate), n = 1 .. the chosen n where it chose
    on = torch.ones(R, A, dtype=torch.bool) if stones is None else stones
    assert torch.equal(at[..., -1], on)
    n = torch.arange(1, K + 1)
    chosen = want.partners > 0
    assert bool(at[chosen & (n[None, None, :] <= want.partners[..., None]).any(-1)].any())
    assert bool((at | ~(n <= want.partners[..., None]))[chosen].all())
    # and fewer queries than every estimate: z_{-i}, [z,] z_{+K} (in the base batch without
    # stones, with the loop's padding where they stand somewhere) and the loop's
    assert needed.queries < every.queries
    base = R * A * (1 + estimated_g + (stones is None))
    assert needed.queries == base + int(at.sum()) - R * A * (stones is None) + _padding(est, stones)


def _padding(est, stones):
    """The loop pads each agent's queries to the largest count; the padding is not stored (nor
    is z_{+K}'s, asked in the loop's way where stones stand somewhere)."""
    columns = est.plus_at.unbind(-1) if stones is not None else est.plus_at[..., :-1].unbind(-1)
    return sum(int(at_n.sum(0).max()) * A - int(at_n.sum()) for at_n in columns)


def test_the_loop_stops_at_the_first_improving_n():
    """Optimism that makes D++(1) beat D everywhere ends every search at n = 1: z_{-i}, z_{+K}
    and z_{+1} per rover-step, nothing in between."""
    g, x, x_minus, x_plus = _features(seed=3)
    est_fn = _Closed(alpha=1000.0)
    est = needed_plus_estimates(
        est_fn, g, x, x_minus, x_plus, estimated_g=False, stones=None, threshold=0.0
    )
    out = algorithm1(g, est.g_minus, est.g_plus, est.std, 0.0)
    assert bool((out.partners == 1).all())
    assert torch.equal(est.plus_at.sum(-1), torch.full((R, A), 2))
    assert est_fn.queries == R * A * 3


@pytest.mark.parametrize("uncertain", [True, False])
def test_with_the_stones_off_everywhere_only_z_minus_i_is_queried(uncertain):
    """No rover-step has its stones on: Algorithm 1 returns D everywhere, and the model answers
    z_{-i} alone (no z_{+K} for the early return, no loop); the fills keep the std's kind."""
    g, x, x_minus, x_plus = _features(seed=5)
    est_fn = _Closed(uncertain=uncertain)
    off = torch.zeros(R, A, dtype=torch.bool)
    est = needed_plus_estimates(
        est_fn, g, x, x_minus, x_plus, estimated_g=False, stones=off, threshold=0.0
    )
    assert est_fn.queries == R * A
    assert not bool(est.plus_at.any()) and bool(torch.isneginf(est.g_plus).all())
    assert (est.std is None) == (not uncertain)
    out = algorithm1(g, est.g_minus, est.g_plus, est.std, 0.0)
    torch.testing.assert_close(out.reward, g[:, None] - est.g_minus, rtol=0, atol=0)
    assert not bool(out.partners.any())


class _Float32(_Closed):
    """_Closed in float32 (a float32 model with a std)."""

    def __call__(self, q):
        return tuple(v.float() for v in super().__call__(q))


@pytest.mark.parametrize("estimated_g", [False, True])
@pytest.mark.parametrize("share", [0.0, 0.5, 1.0])
def test_the_fills_keep_the_model_dtypes_whatever_the_stones(estimated_g, share):
    """A float32 model with a std: g_plus and g_plus_mean in the full path's dtype (float64
    under eq. 4's anchoring at the float64 G, the model's otherwise) and the std in the model's,
    with no stone on anywhere (nothing asked but z_{-i}), some on, or every one."""
    g, x, x_minus, x_plus = _features(seed=7)
    stones = x[..., 1] < share
    est = needed_plus_estimates(
        _Float32(), g, x, x_minus, x_plus, estimated_g=estimated_g, stones=stones, threshold=0.0
    )
    want = torch.float64 if estimated_g else torch.float32
    assert est.g_plus.dtype == want and est.g_plus_mean.dtype == want
    assert est.std.dtype == torch.float32


def _sparse_source(plus_queries, shaping, features, n=4, k=3):
    from egr_gp.models.sparse import SparseGPConfig, SparseGPRewardModel
    from egr_gp.shaping.model_counterfactuals import ModelCounterfactuals

    torch.manual_seed(0)
    model = SparseGPRewardModel(n, 3, SparseGPConfig(fit_every=0, n_inducing=8))
    return ModelCounterfactuals(
        model, shaping, features, max_partners=k, world=(10.0, 10.0), plus_queries=plus_queries
    )


def _rollout(b=3, t=4, n=4, seed=1):
    from egr_gp.shaping.counterfactuals import Rollout

    gen = torch.Generator().manual_seed(seed)
    positions = 4 + 2 * torch.rand(b, t + 1, n, 2, generator=gen)
    obs = 2 * torch.rand(b, t, n, 8, generator=gen)
    g = (torch.rand(b, t, generator=gen) > 0.5).float() * 3
    return Rollout(positions, obs, g, None)


@pytest.mark.parametrize("estimated_g", [False, True])
@pytest.mark.parametrize("stones_near_pois", [0.0, 1.0])
def test_the_sparse_gp_source_shapes_the_same_rewards(estimated_g, stones_near_pois):
    """Through ModelCounterfactuals with a fitted sparse GP: the counterfactuals of
    plus_queries=needed give Algorithm 1's rewards and partners of plus_queries=stones."""
    from egr_gp.shaping.features import FeatureConfig
    from egr_gp.shaping.rules import stepping_stones

    shaping = ShapingConfig(alpha=0.5, estimated_g=estimated_g, stones_near_pois=stones_near_pois)
    features = FeatureConfig(count_radius=2.0)
    full = _sparse_source("stones", shaping, features)
    lazy = _sparse_source("needed", shaping, features)
    rollout = _rollout()
    full.observe(rollout)
    lazy.observe(rollout)
    lazy.model.load_state_dict(full.model.state_dict())
    a, b = full(_rollout(seed=2)), lazy(_rollout(seed=2))
    assert a.plus_at is None and b.plus_at.shape == a.g_plus.shape
    assert not bool(b.plus_at.all())  # something was skipped
    torch.testing.assert_close(b.g_minus, a.g_minus, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(b.g_plus[b.plus_at], a.g_plus[b.plus_at], rtol=1e-12, atol=1e-12)
    sa, sb = stepping_stones(a, 4, 0.0), stepping_stones(b, 4, 0.0)
    torch.testing.assert_close(sb.reward, sa.reward, rtol=1e-6, atol=1e-9)
    assert torch.equal(sb.partners, sa.partners)
    assert sb.stats["posterior_std_mean"] == pytest.approx(float(a.std[b.plus_at].mean()))


def test_bad_plus_queries_are_refused_with_the_field():
    from egr_gp.shaping.features import FeatureConfig

    with pytest.raises(ValueError, match="plus_queries must be one of"):
        _sparse_source("some", ShapingConfig(), FeatureConfig())


class _Step:
    """A model that knows each rover-step's G (feature 3) and sees a coupling: its estimate of
    G(z_{+n}) is G + 0.2 (plus a small wobble) below the rover-step's own threshold (feature 1)
    and jumps by ``value`` from there; at z_{-i} it is G - 2. So D = 2 beats D++(n) below the
    jump, D++(n) falls with n until the jump, and searches run deep (up to n = K) where the
    jump is late. With ``ties`` every estimate below the jump is G itself with std 0, so
    D++(n) = D++(n - 1) = D = 0 exactly. Feature 0 is n (0 at z, -1 at z_{-i}), feature 2 a
    per-entry wobble; outputs in ``dtype``."""

    def __init__(self, dtype=torch.float64, value=20.0, ties=False, alpha=0.5):
        self.dtype, self.value, self.ties, self.alpha = dtype, value, ties, alpha

    def __call__(self, q):
        count, jump_at, wobble, g = q.unbind(-1)
        jump = self.value * ((count >= jump_at) & (count > 0)).to(q.dtype)
        below = 0.0 if self.ties else 0.2 + 0.02 * torch.sin(7 * wobble)
        minus = 0.0 if self.ties else -2.0
        mean = g + torch.where(count < 0, minus, below + jump)
        std = 0 * wobble if self.ties else 0.25 + 0.2 * torch.cos(5 * wobble)
        mean, std = mean.to(self.dtype), std.to(self.dtype)
        return mean, mean + self.alpha * std, std


def _step_features(seed=0):
    gen = torch.Generator().manual_seed(seed)
    n = torch.arange(1, K + 1, dtype=torch.float64)
    jump_at = torch.randint(1, K + 2, (R, A), generator=gen).double()  # K + 1: never
    wobble = torch.rand(R, A, K + 2, generator=gen, dtype=torch.float64)
    g = torch.randint(0, 24, (R,), generator=gen).double() / 8  # exact in float32 too

    def feats(count, w):
        return torch.stack([count, jump_at, w, g[:, None].expand(R, A)], -1)

    x = feats(torch.zeros(R, A, dtype=torch.float64), wobble[..., 0])
    x_minus = feats(-torch.ones(R, A, dtype=torch.float64), wobble[..., 1])
    x_plus = torch.stack([feats(n[j].expand(R, A), wobble[..., 2 + j]) for j in range(K)], 2)
    return g, x, x_minus, x_plus


def _needed_reference(g, g_minus, g_plus, sigma, threshold):
    """A slow loop over rover-steps: which z_{+n} (n < K) Algorithm 1 reads, for each."""
    r, a, k = g_plus.shape
    read = torch.zeros(r, a, k - 1, dtype=torch.bool)
    for i in range(r):
        for j in range(a):
            d = float(g[i] - g_minus[i, j])
            if float((g_plus[i, j, -1] - g[i]) / k) <= d:
                continue  # the early return reads n = K only
            prev = d
            for n in range(1, k):
                read[i, j, n - 1] = True
                dpp = float((g_plus[i, j, n - 1] - g[i]) / n)
                if dpp > prev or (sigma is not None and float(sigma[i, j, n - 1]) < threshold):
                    break
                prev = dpp
    return read


@pytest.mark.parametrize("estimated_g", [False, True])
@pytest.mark.parametrize("threshold", [0.0, 0.1])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("ties", [False, True])
def test_deep_searches_and_ties_query_exactly_what_algorithm1_reads(
    estimated_g, threshold, dtype, ties
):
    """Searches that run to n = K (the jump at the last n, or none) and exact ties (an untrained
    model's mean 0 and std 0): the same reward and partners as with every estimate, and the
    queried z_{+n} below K are exactly those a slow loop over Algorithm 1 reads, no more."""
    g, x, x_minus, x_plus = _step_features()
    model = _Step(dtype=dtype, ties=ties)
    g_minus, g_plus, s = _every(model, g, x, x_minus, x_plus, estimated_g, None)
    want = algorithm1(g, g_minus, g_plus, s, threshold)
    est = needed_plus_estimates(
        model, g, x, x_minus, x_plus, estimated_g=estimated_g, stones=None, threshold=threshold
    )
    assert est.g_plus.dtype == g_plus.dtype  # float32 stays float32 unless eq. 4 promotes it
    got = algorithm1(g, est.g_minus, est.g_plus, est.std, threshold)
    assert torch.equal(got.reward, want.reward) and torch.equal(got.partners, want.partners)
    read = _needed_reference(g, g_minus, g_plus, s, threshold)
    assert torch.equal(est.plus_at[..., :-1], read)
    # some searches reach n = K - 1 (not with ties and a threshold: std 0 breaks at n = 1) ...
    assert bool(read[..., -1].any()) or ties and threshold > 0
    assert bool((want.partners == K).any()) or threshold > 0  # ... and some return K (no break)
    assert bool((want.partners == 0).any())  # and some return D


def test_stones_within_radii_for_a_per_rover_model():
    """A per-rover model's stepping stones under reward.stones_within_radii: -inf exactly where
    the rover is farther than k radii from every POI, through both plus_queries paths, which
    give Algorithm 1 the same rewards."""
    from egr_gp.domain.layouts import Layout
    from egr_gp.shaping.features import FeatureConfig
    from egr_gp.shaping.rules import stepping_stones

    rollout = _rollout(seed=5)
    b, n = rollout.positions.shape[0], rollout.positions.shape[2]
    pois = torch.tensor([[4.5, 4.5], [5.5, 5.8]]).expand(b, 2, 2).clone()
    radius = torch.tensor([[0.6, 0.9]]).expand(b, 2).clone()
    rollout.layout = Layout(
        pois, torch.ones(b, 2), radius, torch.full((b, 2), 2), rollout.positions[:, 0]
    )
    pos = rollout.positions[:, 1:]
    d = (pos[:, :, None] - pois[:, None, :, None]).norm(dim=-1)  # [B, T, P, N]
    near = (d / radius[:, None, :, None]).amin(2) <= 1.2
    assert bool(near.any()) and bool((~near).any())
    shaping = ShapingConfig(alpha=0.5, stones_within_radii=1.2)
    features = FeatureConfig(count_radius=2.0)
    full, lazy = (
        _sparse_source("stones", shaping, features),
        _sparse_source("needed", shaping, features),
    )
    full.observe(rollout)
    lazy.model.load_state_dict(full.model.state_dict())
    a, c = full(rollout), lazy(rollout)
    assert bool(torch.isinf(a.g_plus[~near]).all()) and bool(torch.isfinite(a.g_plus[near]).all())
    sa, sc = stepping_stones(a, n, 0.0), stepping_stones(c, n, 0.0)
    torch.testing.assert_close(sc.reward, sa.reward, rtol=1e-6, atol=1e-9)
    assert torch.equal(sc.partners, sa.partners)
    assert bool((sa.partners[~near] == 0).all())  # no stone far from the POIs


def test_the_two_stone_rules_are_exclusive_and_in_range():
    from egr_gp.shaping.stepping_stones import validate_shaping_config

    with pytest.raises(ValueError, match="stones_within_radii must be >= 0"):
        validate_shaping_config(ShapingConfig(stones_within_radii=-1.0))
    with pytest.raises(ValueError, match="set one of them"):
        validate_shaping_config(ShapingConfig(stones_near_pois=1.0, stones_within_radii=1.0))
