"""The team counterfactual source against a brute-force loop: every rover deleted (or copied)
and the joint state's features recomputed, one team-model prediction per counterfactual."""

from __future__ import annotations

import pytest
import torch

from egr_gp.domain.layouts import Layout
from egr_gp.models.team import TeamGPConfig, TeamGPRewardModel
from egr_gp.shaping.acquisition import optimistic_value
from egr_gp.shaping.counterfactuals import Rollout
from egr_gp.shaping.features import FeatureConfig, PoiSites, make_feature_map
from egr_gp.shaping.stepping_stones import ShapingConfig
from egr_gp.shaping.team_counterfactuals import TeamCounterfactuals

WORLD = (10.0, 10.0)
B, T, N, K, G = 4, 2, 4, 2, 2


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _rollout(seed=0, b=B):
    """Rovers bunched near two POIs (so that removals and copies change counts)."""
    gen = torch.Generator().manual_seed(seed)
    pois = torch.tensor([[3.0, 3.0], [7.0, 6.0]]).expand(b, 2, 2)
    near = pois[:, torch.tensor([0, 0, 1, 1])].unsqueeze(1)  # [b, 1, N, 2]
    positions = near + 2.5 * (torch.rand(b, T + 1, N, 2, generator=gen) - 0.5)
    layout = Layout(
        pois.clone(),
        torch.ones(b, 2),
        torch.tensor([[2.0, 1.5]]).expand(b, 2).clone(),
        torch.tensor([[2, 3]]).expand(b, 2).clone(),
        positions[:, 0],
    )
    obs = torch.rand(b, T, N, 8, generator=gen)
    g = torch.rand(b, T, generator=gen) * 3
    return Rollout(positions, obs, g, layout)


def _source(features, model, **kw):
    shaping = kw.pop("shaping", ShapingConfig(alpha=0.7))
    return TeamCounterfactuals(
        model, shaping, features, max_partners=K, world=WORLD, groups=model.n_groups, **kw
    )


def _trained(features, groups=G, seed=1):
    """A model that has seen (a little) data in every group, so that its means are not 0."""
    fmap = make_feature_map(features, world=WORLD)
    model = TeamGPRewardModel(groups, fmap.dim, TeamGPConfig(fit_every=0, n_inducing=16))
    src = _source(features, model)
    src.observe(_rollout(seed=seed, b=2 * groups))
    return model


FEATURES = [
    FeatureConfig(kind="poi_relative"),
    FeatureConfig(count_radius=2.0, count_cap=3),
]


@pytest.mark.parametrize("features", FEATURES, ids=["poi_relative", "position_count"])
@pytest.mark.parametrize("anchored", [True, False])
def test_the_source_is_the_brute_force_loop(features, anchored):
    model = _trained(features)
    rollout = _rollout(seed=5)
    cf = _source(features, model, anchored=anchored, chunk=3)(rollout)  # chunks of 3 of 4
    fmap = make_feature_map(features, world=WORLD)
    alpha = 0.7
    for b in range(B):
        grp = b // (B // G)
        sites = PoiSites(
            *(
                x[b : b + 1]
                for x in (rollout.layout.pois, rollout.layout.radius, rollout.layout.coupling)
            )
        )
        for t in range(T):
            pos = rollout.positions[b, t + 1]
            g = float(rollout.g[b, t])

            def team(p, sites=sites, grp=grp):  # the model's sum over rovers at p [n, 2]
                x, _, _ = fmap(p[None], None, K, layout=sites)
                states = x.double().expand(G, 1, -1, -1)
                mean, std = model.predict(states)
                return float(mean[grp, 0]), float(std[grp, 0])

            g_hat = team(pos)[0]
            for i in range(N):
                g_minus = team(pos[torch.arange(N) != i])[0]
                want = g - (g_hat - g_minus) if anchored else g_minus
                assert float(cf.g_minus[b, t, i]) == pytest.approx(want, abs=1e-9)
                for n in range(1, K + 1):
                    mean, std = team(torch.cat([pos, pos[i].expand(n, 2)]))
                    opt = float(optimistic_value(torch.tensor(mean), torch.tensor(std), alpha))
                    want = g + (opt - g_hat) if anchored else opt
                    # n copies as one term of weight n + 1: the same sum, rounded otherwise
                    assert float(cf.g_plus[b, t, i, n - 1]) == pytest.approx(want, abs=1e-6)
                    want = g + (mean - g_hat) if anchored else mean
                    assert float(cf.g_plus_mean[b, t, i, n - 1]) == pytest.approx(want, abs=1e-9)
                    assert float(cf.std[b, t, i, n - 1]) == pytest.approx(std, abs=1e-6)
    assert torch.equal(cf.g, rollout.g.double()) and cf.estimated


def test_with_no_data_the_anchored_estimates_are_g():
    features = FEATURES[0]
    model = TeamGPRewardModel(G, 3, TeamGPConfig(fit_every=0))
    rollout = _rollout()
    cf = _source(features, model)(rollout)
    g = rollout.g.double()
    assert torch.equal(cf.g_minus, g.unsqueeze(-1).expand(B, T, N))
    assert torch.equal(cf.g_plus_mean, g[..., None, None].expand(B, T, N, K))
    # optimism alone: alpha * clip(prior std of the sum at z_{+n}, 0.4, 1.2)
    torch.testing.assert_close(cf.g_plus - cf.g_plus_mean, 0.7 * cf.std.clamp(0.4, 1.2))
    assert bool((cf.std > 0).all())


def test_observe_feeds_each_group_its_worlds_steps():
    features = FEATURES[0]
    model = TeamGPRewardModel(G, 3, TeamGPConfig(fit_every=0))
    rollout = _rollout()
    stats = _source(features, model).observe(rollout)
    assert stats["model_n_seen"] == (B // G) * T and model.n_held == (B // G) * T
    fmap = make_feature_map(features, world=WORLD)
    x, _, _ = fmap(
        rollout.positions[:, 1:].reshape(B * T, N, 2),
        None,
        K,
        layout=PoiSites.from_layout(rollout.layout, T),
    )
    torch.testing.assert_close(model.x_held, x.double().reshape(G, -1, N, 3))
    torch.testing.assert_close(model.y_held, rollout.g.double().reshape(G, -1))


def test_one_group_equals_its_share_of_a_two_group_source():
    """groups=2 on 4 worlds is two groups=1 sources on 2 worlds each (the seed axis)."""
    features = FEATURES[0]
    both = TeamGPRewardModel(2, 3, TeamGPConfig(fit_every=0), seeds=[0, 1])
    one = TeamGPRewardModel(1, 3, TeamGPConfig(fit_every=0), seeds=[1])
    rollout = _rollout()
    half = Rollout(
        rollout.positions[2:],
        rollout.obs[2:],
        rollout.g[2:],
        Layout(
            *(
                x[2:]
                for x in (
                    rollout.layout.pois,
                    rollout.layout.values,
                    rollout.layout.radius,
                    rollout.layout.coupling,
                    rollout.layout.rover_start,
                )
            )
        ),
    )
    _source(features, both).observe(rollout)
    _source(features, one).observe(half)
    a, b = _source(features, both)(rollout), _source(features, one)(half)
    for x, y in zip(a, b, strict=True):
        if isinstance(x, torch.Tensor):
            torch.testing.assert_close(x[2:], y, rtol=1e-12, atol=1e-12)


def test_only_what_is_asked_for_and_stones_near_pois():
    features = FEATURES[0]
    model = _trained(features)
    rollout = _rollout()
    cf = _source(features, model)(rollout, minus=False, plus=True)
    assert cf.g_minus is None and cf.g_plus.shape == (B, T, N, K)
    cf = _source(features, model)(rollout, minus=True, plus=False)
    assert cf.g_plus is None and cf.std is None and cf.g_minus.shape == (B, T, N)
    stones = _source(features, model, shaping=ShapingConfig(stones_near_pois=0.5))(rollout)
    near = rollout.obs[..., :4].amax(-1) >= 0.5
    assert bool(torch.isinf(stones.g_plus[~near]).all())
    assert bool(torch.isfinite(stones.g_plus[near]).all()) and bool((~near).any())


@pytest.mark.parametrize("transform", ["clip", "normalize"])
def test_plus_queries_where_stones_are_on_equal_all_queries_there(transform):
    """plus_queries=stones estimates z_{+n} at the near rover-steps only: there every estimate
    equals plus_queries=all's, elsewhere g_plus is -inf, std 0 and the mean NaN; plus_at
    marks them and the shaped reward (Algorithm 1) is the same."""
    from egr_gp.shaping.rules import Shaped, shaped_stats
    from egr_gp.shaping.stepping_stones import algorithm1

    features = FEATURES[0]
    model = _trained(features)
    rollout = _rollout(seed=3)
    shaping = ShapingConfig(alpha=0.7, stones_near_pois=0.6, std_transform=transform)
    all_ = _source(features, model, shaping=shaping, plus_queries="all", chunk=3)(rollout)
    some = _source(features, model, shaping=shaping, chunk=3)(rollout)  # the default
    near = rollout.obs[..., :4].amax(-1) >= 0.6
    assert bool(near.any()) and bool((~near).any())
    assert all_.plus_at is None and torch.equal(some.plus_at, near)
    for name in ("g_plus", "g_plus_mean", "std"):
        x, y = getattr(some, name), getattr(all_, name)
        torch.testing.assert_close(x[near], y[near], rtol=1e-12, atol=1e-12)
    assert bool(torch.isneginf(some.g_plus[~near]).all()) and bool(
        torch.isneginf(all_.g_plus[~near]).all()
    )
    assert bool(torch.isnan(some.g_plus_mean[~near]).all()) and bool((some.std[~near] == 0).all())
    torch.testing.assert_close(some.g_minus, all_.g_minus, rtol=0, atol=0)
    flat = lambda cf: (  # noqa: E731
        cf.g.reshape(-1),
        cf.g_minus.reshape(B * T, N),
        cf.g_plus.reshape(B * T, N, K),
    )
    r_all = algorithm1(*flat(all_), threshold=0.0)
    r_some = algorithm1(*flat(some), threshold=0.0)
    torch.testing.assert_close(r_some.reward, r_all.reward, rtol=1e-12, atol=1e-12)
    partners = r_some.partners.reshape(B, T, N)
    stats = shaped_stats(Shaped(r_some.reward.reshape(B, T, N), partners, {}), some)
    assert stats["posterior_std_mean"] == pytest.approx(float(all_.std[near].mean()), rel=1e-10)


# (alpha, stones_near_pois, threshold, std_units, reward scale, what the case must reach): with
# the trained fixture, alpha 0 leaves some rover-steps looking past n = 1 (n = 2 is queried),
# threshold 1.0 breaks the loop at some std (min std 0.93), and a reward scale of 3 in
# reward_scale units changes which rover-steps stop where
NEEDED_CASES = {
    "deep": (0.0, 0.0, 0.0, "absolute", None, "n2"),
    "break": (0.1, 0.0, 1.0, "absolute", None, "break"),
    "stones": (0.7, 0.6, 0.0, "absolute", None, "n1"),
    "scale_units": (0.7, 0.0, 0.0, "reward_scale", 3.0, "n1"),
}


@pytest.mark.parametrize("transform", ["clip", "normalize"])
@pytest.mark.parametrize("anchored", [True, False])
@pytest.mark.parametrize("case", list(NEEDED_CASES))
def test_needed_queries_give_algorithm1_what_all_queries_give(transform, anchored, case):
    """plus_queries=needed estimates z_{+K} where the stones are on and z_{+n} only where
    Algorithm 1 is still looking: every estimate it makes equals plus_queries=all's (two groups,
    blocks of 3 world-steps, K = 3), the rest is -inf / NaN / 0 and marked by plus_at, and
    Algorithm 1's rewards and partner counts are the same; the cases reach n = 2, the std break,
    stones near POIs only and the std in reward-scale units."""
    from egr_gp.shaping.stepping_stones import algorithm1

    alpha, stones_near_pois, threshold, units, scale, reach = NEEDED_CASES[case]
    features, k = FEATURES[0], 3
    fmap = make_feature_map(features, world=WORLD)
    model = TeamGPRewardModel(
        G, fmap.dim, TeamGPConfig(fit_every=0, n_inducing=16, reward_scale=scale)
    )
    _source(features, model).observe(_rollout(seed=1, b=2 * G))
    rollout = _rollout(seed=5)
    shaping = ShapingConfig(
        alpha=alpha,
        stones_near_pois=stones_near_pois,
        std_transform=transform,
        threshold=threshold,
        std_units=units,
    )

    def source(plus_queries):
        return TeamCounterfactuals(
            model,
            shaping,
            features,
            max_partners=k,
            world=WORLD,
            groups=G,
            anchored=anchored,
            chunk=3,
            plus_queries=plus_queries,
        )(rollout)

    all_, needed = source("all"), source("needed")
    at = needed.plus_at
    assert at.shape == (B, T, N, k)
    # z_{+K} where the stones are on (everywhere without a rule): the early return reads it
    if stones_near_pois:
        assert torch.equal(at[..., -1], torch.isfinite(all_.g_plus[..., -1]))
        assert not bool(at[..., -1].all())
    else:
        assert bool(at[..., -1].all())
    assert bool(at[..., :-1].any()) and not bool(at[..., :-1].all())  # some n < K, not all
    if reach == "n2":
        assert bool(at[..., 1].any())  # the loop's second pass ran
    if reach == "break":
        assert bool((needed.std[at] < threshold).any())  # the break fired somewhere
    torch.testing.assert_close(needed.g_minus, all_.g_minus, rtol=1e-12, atol=1e-12)
    for name in ("g_plus", "g_plus_mean", "std"):
        x, y = getattr(needed, name), getattr(all_, name)
        torch.testing.assert_close(x[at], y[at], rtol=1e-12, atol=1e-12)
    assert bool(torch.isneginf(needed.g_plus[~at]).all())
    assert bool(torch.isnan(needed.g_plus_mean[~at]).all()) and bool((needed.std[~at] == 0).all())

    def shaped(cf):
        return algorithm1(
            cf.g.reshape(-1),
            cf.g_minus.reshape(B * T, N),
            cf.g_plus.reshape(B * T, N, k),
            cf.std.reshape(B * T, N, k),
            threshold,
        )

    r_all, r_needed = shaped(all_), shaped(needed)
    torch.testing.assert_close(r_needed.reward, r_all.reward, rtol=1e-12, atol=1e-12)
    assert torch.equal(r_needed.partners, r_all.partners)
    assert bool((r_all.partners > 0).any())  # some rover-steps take a stepping stone


def test_normalised_std_uses_the_prior_std_of_each_sum():
    features = FEATURES[0]
    model = TeamGPRewardModel(G, 3, TeamGPConfig(fit_every=0))
    shaping = ShapingConfig(alpha=1.0, std_transform="normalize", std_range=[0.0, 1.0])
    cf = _source(features, model, shaping=shaping)(_rollout())
    # no data: the std is the prior's everywhere, so the normalised std is the range's top
    torch.testing.assert_close(
        cf.g_plus - cf.g_plus_mean, torch.ones(B, T, N, K, dtype=torch.float64)
    )


def test_bad_arguments_are_refused_with_the_field():
    model = TeamGPRewardModel(G, 3, TeamGPConfig(fit_every=0))
    with pytest.raises(ValueError, match="gives no team states"):
        _source(FeatureConfig(kind="sensors"), TeamGPRewardModel(G, 8))
    with pytest.raises(ValueError, match=r"dim \(8\) must be features.kind='position_count'"):
        _source(FeatureConfig(), TeamGPRewardModel(G, 8))
    with pytest.raises(ValueError, match=r"groups \(2\) must divide the number of worlds B = 3"):
        _source(FEATURES[0], model)(_rollout(b=3))
    with pytest.raises(
        ValueError, match=r"plus_queries must be one of \('stones', 'all', 'needed'\)"
    ):
        _source(FEATURES[0], model, plus_queries="near")
    with pytest.raises(ValueError, match=r"groups \(1\) must equal"):
        TeamCounterfactuals(model, ShapingConfig(), FEATURES[0], max_partners=K, world=WORLD)
    rollout = _rollout()
    rollout.layout = None
    with pytest.raises(ValueError, match="needs the rollout's layout"):
        _source(FEATURES[0], model)(rollout)


def test_std_in_reward_scale_units_uses_each_groups_scale():
    """std_units=reward_scale: the clip range is in units of the group's reward scale."""
    features = FEATURES[0]
    model = TeamGPRewardModel(G, 3, TeamGPConfig(fit_every=0, reward_scale=4.0))
    shaping = ShapingConfig(alpha=1.0, std_units="reward_scale", std_range=[0.0, 0.01])
    cf = _source(features, model, shaping=shaping)(_rollout())
    # the prior std is far above 0.01 reward scales: the optimism is the clip's top, 0.04
    torch.testing.assert_close(cf.g_plus - cf.g_plus_mean, torch.full((B, T, N, K), 0.04).double())


def _within(rollout, k):
    """The rover-steps within k radii of a POI, from the positions and the layout directly."""
    pos = rollout.positions[:, 1:]  # [B, T, N, 2]
    pois = rollout.layout.pois[:, None, :, None, :]  # [B, 1, P, 1, 2]
    d = (pos[:, :, None] - pois).norm(dim=-1)  # [B, T, P, N]
    return (d / rollout.layout.radius[:, None, :, None]).amin(2) <= k


@pytest.mark.parametrize("plus_queries", ["stones", "needed"])
def test_stones_within_radii_are_on_exactly_near_a_poi(plus_queries):
    """reward.stones_within_radii: g_plus is -inf exactly at the rover-steps farther than k
    radii from every POI (a loop-free reference from the positions), for the team GP's full and
    needed paths."""
    features = FEATURES[0]
    model = _trained(features)
    rollout = _rollout(seed=4)
    near = _within(rollout, 0.8)
    assert bool(near.any()) and bool((~near).any())
    shaping = ShapingConfig(alpha=0.7, stones_within_radii=0.8)
    cf = _source(features, model, shaping=shaping, plus_queries=plus_queries)(rollout)
    assert bool(torch.isinf(cf.g_plus[~near]).all())
    assert bool(torch.isfinite(cf.g_plus[near].amax(-1)).all())  # at least z_{+K} there


class _SpelledOut:
    """A count map seen only through ``team_states`` (a registered map of that kind would be a
    plugin's): the source takes its generic path, the sums through their changed terms."""

    def __init__(self, fmap):
        self._fmap = fmap

    def __getattr__(self, name):
        if name == "team_counts":
            raise AttributeError(name)
        return getattr(self._fmap, name)


@pytest.mark.parametrize("plus_queries", ["stones", "all", "needed"])
@pytest.mark.parametrize("features", FEATURES, ids=["poi_relative", "position_count"])
@pytest.mark.parametrize("stones_near_pois", [0.0, 0.6])
def test_the_count_path_is_the_generic_path(plus_queries, features, stones_near_pois):
    """A count map's queries as swapped terms (two kernel rows per rover and world-step) give
    what the generic path gives through each query's changed terms: every estimate, its std,
    the fills and plus_at (blocks of 3 world-steps, normalised std, alpha 0 so that the needed
    loop goes past n = 1)."""
    model = _trained(features)
    rollout = _rollout(seed=4)
    shaping = ShapingConfig(alpha=0.0, stones_near_pois=stones_near_pois, std_transform="normalize")
    fast = _source(features, model, shaping=shaping, plus_queries=plus_queries, chunk=3)
    generic = _source(features, model, shaping=shaping, plus_queries=plus_queries, chunk=3)
    generic.fmap = _SpelledOut(generic.fmap)
    assert hasattr(fast.fmap, "team_counts") and not hasattr(generic.fmap, "team_counts")
    got, want = fast(rollout), generic(rollout)
    for name in ("g_minus", "g_plus", "g_plus_mean", "std"):
        torch.testing.assert_close(
            getattr(got, name), getattr(want, name), rtol=1e-12, atol=1e-12, equal_nan=True
        )
    assert (got.plus_at is None) == (want.plus_at is None)
    if got.plus_at is not None:
        assert torch.equal(got.plus_at, want.plus_at)
    assert bool(torch.isfinite(got.g_plus).any())  # some estimates to compare
