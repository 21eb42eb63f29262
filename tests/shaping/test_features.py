"""Feature maps: how removal and partners enter a reward model's input."""

from __future__ import annotations

import pytest
import torch

from egr_gp.shaping.features import FeatureConfig, counterfactual_features


def test_features_express_removal_and_partners():
    positions = torch.tensor([[[5.0, 5.0], [6.0, 5.0], [20.0, 20.0]]])
    x, xm, xp = counterfactual_features(
        FeatureConfig(count_radius=3.0), positions, None, 2, world=(30.0, 30.0)
    )
    k_max = 3 + 2
    torch.testing.assert_close(x[0, :, 2], torch.tensor([2.0, 2.0, 1.0]) / k_max)
    torch.testing.assert_close(xm[0, :, 2], torch.tensor([1.0, 1.0, 0.0]) / k_max)
    torch.testing.assert_close(
        xp[0, :, :, 2], torch.tensor([[3.0, 4.0], [3.0, 4.0], [2.0, 3.0]]) / k_max
    )
    torch.testing.assert_close(x[0, :, :2], positions[0] / 30.0)
    obs = torch.rand(1, 3, 8)
    s, sm, sp = counterfactual_features(
        FeatureConfig(kind="sensors"), positions, obs, 2, world=(30.0, 30.0)
    )
    raw = lambda f: f / (1 - f)  # noqa: E731 - invert the squash
    torch.testing.assert_close(raw(s[..., 4:]) - raw(sm[..., 4:]), torch.full((1, 3, 4), 0.25))
    torch.testing.assert_close(raw(sp[..., 1, 4:]) - raw(s[..., 4:]), torch.full((1, 3, 4), 0.5))
    torch.testing.assert_close(s[..., :4], sm[..., :4])


def test_a_count_cap_folds_counts_beyond_it_onto_it():
    """Cap 3 (the coupling): counts 1, 2, 3 map to 1/3, 2/3, 1 and every larger one to 1."""
    positions = torch.tensor([[[5.0, 5.0], [6.0, 5.0], [5.0, 6.0], [6.0, 6.0], [20.0, 20.0]]])
    x, xm, xp = counterfactual_features(
        FeatureConfig(count_radius=3.0, count_cap=3), positions, None, 2, world=(30.0, 30.0)
    )
    torch.testing.assert_close(x[0, :, 2], torch.tensor([1.0, 1.0, 1.0, 1.0, 1 / 3]))  # 4 -> 3
    torch.testing.assert_close(xm[0, :, 2], torch.tensor([1.0, 1.0, 1.0, 1.0, 0.0]))  # 3, 0
    torch.testing.assert_close(xp[0, 4, :, 2], torch.tensor([2 / 3, 1.0]))
    assert float(xp.max()) <= 1.0  # no partner query beyond the cap
    with pytest.raises(ValueError, match="count_cap"):
        counterfactual_features(FeatureConfig(count_cap=-1), positions, None, 2, world=(30.0, 30.0))


# -- feature maps as classes -------------------------------------------------------------------

from egr_gp.domain.layouts import Layout  # noqa: E402
from egr_gp.shaping.features import (  # noqa: E402
    FEATURE_MAPS,
    FeatureMap,
    PoiSites,
    feature_dim,
    make_feature_map,
    validate_feature_config,
)


def _reference(cfg, positions, obs, k, world, min_dist=1.0):
    """The string-switch implementation the classes replace (position_count and sensors)."""
    shifts = torch.arange(-1, k + 1, dtype=positions.dtype)
    if cfg.kind == "position_count":
        count = (torch.cdist(positions, positions) < cfg.count_radius).sum(-1).to(positions.dtype)
        c = count.unsqueeze(-1) + shifts
        c = c.clamp(max=cfg.count_cap) / cfg.count_cap if cfg.count_cap else c / (3 + k)
        xy = (positions / torch.tensor(world, dtype=positions.dtype)).unsqueeze(-2)
        feats = torch.cat([xy.expand(*c.shape, 2), c.unsqueeze(-1)], dim=-1)
    else:
        rovers = obs[..., 4:].unsqueeze(-2) + ((1.0 + shifts) / (4 * min_dist))[:, None]
        raw = torch.cat([obs[..., :4].unsqueeze(-2).expand_as(rovers), rovers], dim=-1)
        feats = raw / (1 + raw)
    return feats[..., 1, :], feats[..., 0, :], feats[..., 2:, :]


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize(
    "cfg",
    [FeatureConfig(), FeatureConfig(count_radius=9.0, count_cap=2), FeatureConfig(kind="sensors")],
    ids=["position_count", "capped", "sensors"],
)
def test_the_map_classes_give_the_former_features_bit_for_bit(cfg, dtype):
    gen = torch.Generator().manual_seed(3)
    positions = torch.rand(5, 3, 2, generator=gen, dtype=dtype) * 30
    obs = torch.rand(5, 3, 8, generator=gen, dtype=dtype)
    fmap = FEATURE_MAPS[cfg.kind](cfg, world=(30.0, 20.0), min_dist=0.5)
    assert isinstance(fmap, FeatureMap) and fmap.dim == feature_dim(cfg.kind)
    got = fmap(positions, obs, 4)
    want = _reference(cfg, positions, obs, 4, (30.0, 20.0), min_dist=0.5)
    for a, b in zip(got, want, strict=True):
        assert a.dtype == dtype and torch.equal(a, b)
    wrapped = counterfactual_features(cfg, positions, obs, 4, world=(30.0, 20.0), min_dist=0.5)
    assert all(torch.equal(a, b) for a, b in zip(wrapped, want, strict=True))


def test_the_registry_is_built_from_the_classes_and_names_the_kinds():
    assert set(FEATURE_MAPS) == {"position_count", "sensors", "poi_relative", "poi_occupancy"}
    assert all(issubclass(c, FeatureMap) and c.kind == k for k, c in FEATURE_MAPS.items())
    with pytest.raises(ValueError, match=r"features.kind must be one of \('position_count'"):
        feature_dim("nope")
    with pytest.raises(ValueError, match="features.distance_cap must be > 0"):
        validate_feature_config(FeatureConfig(kind="poi_relative", distance_cap=0.0))
    with pytest.raises(ValueError, match="features.coupling_cap must be > 0"):
        make_feature_map(FeatureConfig(kind="poi_relative", coupling_cap=-1.0), world=(9, 9))
    with pytest.raises(ValueError, match="features.count_radius must be > 0"):
        validate_feature_config(FeatureConfig(count_radius=0.0))


# Two POIs: A at (10, 10), radius 2, coupling 2; B at (20, 20), radius 4, coupling 3. Rovers 0 and
# 1 are 1 from A (0.5 radii, inside), rover 2 is 3 from A (1.5 radii, outside), rover 3 is 2 from B
# (0.5 radii, inside) and rover 4 is far from both (nearest: B at 25 / 4 radii).
SITES = PoiSites(
    torch.tensor([[[10.0, 10.0], [20.0, 20.0]]]),
    torch.tensor([[2.0, 4.0]]),
    torch.tensor([[2, 3]]),
)
ROVERS = torch.tensor([[[10.0, 11.0], [11.0, 10.0], [10.0, 13.0], [20.0, 22.0], [40.0, 35.0]]])


def _poi_relative(**kw):
    return make_feature_map(FeatureConfig(kind="poi_relative", **kw), world=(50.0, 50.0))


def test_poi_relative_features_are_distance_in_radii_and_count_in_couplings():
    """distance_cap 2 and coupling_cap 2 (the defaults): features [d / r / 2, k / c / 2, inside]."""
    x, x_minus, x_plus = _poi_relative()(ROVERS, None, 2, layout=SITES)
    want = torch.tensor(
        [
            [0.25, 2 / 2 / 2, 1.0],  # 0.5 radii from A; A holds rovers 0 and 1: k / c = 1
            [0.25, 2 / 2 / 2, 1.0],
            [0.75, 2 / 2 / 2, 0.0],  # 1.5 radii, outside: A's count without it
            [0.25, 1 / 3 / 2, 1.0],  # B holds rover 3 alone
            [1.0, 0.0, 0.0],  # 6.25 radii folds onto the cap; nobody inside B but rover 3...
        ]
    )
    want[4, 1] = 1 / 3 / 2  # ... rover 4's nearest is B, which rover 3 is inside
    torch.testing.assert_close(x[0], want)
    # z_-i: the rover's own contribution to the count goes (only where it is inside)
    minus = want.clone()
    minus[[0, 1], 1], minus[3, 1] = 1 / 2 / 2, 0.0
    torch.testing.assert_close(x_minus[0], minus)
    # z_+n: n partners at its place count where it is inside; k / c folds at 2 couplings
    torch.testing.assert_close(
        x_plus[0, :, :, 1],
        torch.tensor([[3 / 4, 1.0], [3 / 4, 1.0], [0.5, 0.5], [2 / 6, 3 / 6], [1 / 6, 1 / 6]]),
    )
    assert torch.equal(x_plus[..., [0, 2]], x[:, :, None, [0, 2]].expand(-1, -1, 2, -1))


def test_poi_relative_counterfactuals_cross_the_coupling_threshold():
    """Raw k / c >= 1 exactly when the POI's coupling is met: rover 0's removal breaks A's
    (1 -> 1/2), two partners make B's (1/3 -> 1)."""
    cap = 2.0
    x, x_minus, x_plus = _poi_relative(coupling_cap=cap)(ROVERS, None, 2, layout=SITES)
    met = lambda f: f[..., 1] * cap >= 1 - 1e-6  # noqa: E731
    assert met(x[0, 0]) and not met(x_minus[0, 0])
    assert not met(x[0, 3]) and not met(x_plus[0, 3, 0]) and met(x_plus[0, 3, 1])


def test_poi_relative_reads_a_layout_broadcast_over_steps_and_needs_one():
    layout = Layout(SITES.pois, torch.ones(1, 2), SITES.radius, SITES.coupling, ROVERS)
    steps = PoiSites.from_layout(layout, 3)
    assert steps.pois.shape == (3, 2, 2) and torch.equal(steps.coupling[2], SITES.coupling[0])
    x3, _, _ = _poi_relative()(ROVERS.expand(3, -1, -1), None, 1, layout=steps)
    x1, _, _ = counterfactual_features(
        FeatureConfig(kind="poi_relative"), ROVERS, None, 1, world=(50.0, 50.0), layout=layout
    )
    assert torch.equal(x3, x1.expand(3, -1, -1))
    with pytest.raises(ValueError, match="poi_relative.*needs the POIs"):
        _poi_relative()(ROVERS, None, 1)


def test_team_states_recompute_the_other_rovers_counts():
    """Removing rover 0 drops A's count for rovers 1 and 2; adding one partner at rover 0 raises
    it; rover 3 (at B) and rover 4 (outside) do not see A."""
    ts = _poi_relative().team_states(ROVERS, None, 2, layout=SITES)
    x, _, _ = _poi_relative()(ROVERS, None, 2, layout=SITES)
    torch.testing.assert_close(ts.z, x)
    torch.testing.assert_close(ts.minus[0, 0, :, 1], torch.tensor([0.25, 0.25, 0.25, 1 / 6, 1 / 6]))
    torch.testing.assert_close(
        ts.plus[0, 0, 0, :, 1], torch.tensor([0.75, 0.75, 0.75, 1 / 6, 1 / 6])
    )
    # rover 3 removed: B's count for rover 4 (outside B, counted against B) drops to 0
    torch.testing.assert_close(ts.minus[0, 3, :, 1], torch.tensor([0.5, 0.5, 0.5, 0.0, 0.0]))
    assert torch.equal(ts.minus_weight, 1 - torch.eye(5))
    assert ts.plus_weight[0, 1].tolist() == [3.0, 1.0, 1.0, 1.0, 1.0]  # rover 0 and 2 copies


@pytest.mark.parametrize(
    "cfg", [FeatureConfig(count_radius=4.0), FeatureConfig(kind="poi_relative", coupling_cap=3.0)]
)
def test_team_states_agree_with_the_rover_local_counterfactuals(cfg):
    """A rover's own state in z_-i / z_+n is its rover-local x_minus / x_plus, and with it
    removed the other rovers' states are those of the joint state without it."""
    gen = torch.Generator().manual_seed(0)
    positions = torch.rand(6, 4, 2, generator=gen) * 12
    sites = PoiSites(
        torch.rand(6, 3, 2, generator=gen) * 12,
        torch.full((6, 3), 3.0),
        torch.tensor([[2, 1, 3]]).expand(6, 3),
    )
    fmap = make_feature_map(cfg, world=(12.0, 12.0))
    x, x_minus, x_plus = fmap(positions, None, 3, layout=sites)
    ts = fmap.team_states(positions, None, 3, layout=sites)
    idx = torch.arange(4)
    torch.testing.assert_close(ts.minus[:, idx, idx], x_minus)
    torch.testing.assert_close(ts.plus[:, idx, :, idx].transpose(0, 1), x_plus)
    if cfg.kind == "poi_relative":  # no dependence on N: delete rover 1 and recompute
        keep = [0, 2, 3]
        xk, _, _ = fmap(positions[:, keep], None, 3, layout=sites)
        torch.testing.assert_close(ts.minus[:, 1][:, keep], xk)


def test_poi_occupancy_is_poi_relative_and_whether_the_coupling_is_met():
    """poi_occupancy: the three poi_relative features, then 1{k >= c_p} of every state, z_-i
    and z_+n included (a rover alone at a coupling-2 POI meets it only with a partner)."""
    gen = torch.Generator().manual_seed(2)
    positions = torch.rand(5, 4, 2, generator=gen) * 8
    sites = PoiSites(
        torch.rand(5, 2, 2, generator=gen) * 8,
        torch.full((5, 2), 3.0),
        torch.tensor([[2, 3]]).expand(5, 2),
    )
    rel = make_feature_map(FeatureConfig(kind="poi_relative"), world=(8.0, 8.0))
    occ = make_feature_map(FeatureConfig(kind="poi_occupancy"), world=(8.0, 8.0))
    cap = FeatureConfig().coupling_cap
    both = zip(
        rel(positions, None, 2, layout=sites), occ(positions, None, 2, layout=sites), strict=True
    )
    for a, b in both:
        assert torch.equal(b[..., :3], a)
        met = (a[..., 1] * cap >= 1 - 1e-6).float()  # k / c_p >= 1 (below the cap of 2)
        assert torch.equal(b[..., 3], met)
    alone = make_feature_map(FeatureConfig(kind="poi_occupancy"), world=(8.0, 8.0))
    one = torch.tensor([[[1.0, 1.0]]])
    site = PoiSites(torch.tensor([[[1.0, 1.0]]]), torch.tensor([[2.0]]), torch.tensor([[2]]))
    x, x_minus, x_plus = alone(one, None, 2, layout=site)
    assert x[0, 0, 3] == 0 and x_minus[0, 0, 3] == 0 and x_plus[0, 0, :, 3].tolist() == [1, 1]


@pytest.mark.parametrize(
    "cfg",
    [
        FeatureConfig(count_radius=4.0),
        FeatureConfig(kind="poi_relative", coupling_cap=3.0),
        FeatureConfig(kind="poi_occupancy"),
    ],
)
def test_team_counts_give_the_team_states_entries_to_the_bit(cfg):
    """TeamCounts spells out z, z_-i and any z_+n on demand: the same numbers as team_states."""
    gen = torch.Generator().manual_seed(1)
    positions = (torch.rand(2, 5, 4, 2, generator=gen) * 12).flatten(0, 1)  # [10, N, 2]
    sites = PoiSites(
        torch.rand(10, 3, 2, generator=gen) * 12,
        torch.full((10, 3), 3.0),
        torch.tensor([[2, 1, 3]]).expand(10, 3),
    )
    fmap = make_feature_map(cfg, world=(12.0, 12.0))
    ts = fmap.team_states(positions, None, 3, layout=sites)
    tc = fmap.team_counts(positions, None, 3, layout=sites)
    assert torch.equal(tc.z(), ts.z) and torch.equal(tc.minus(), ts.minus)
    minus_weight, plus_weight = tc.weights(3)
    assert torch.equal(minus_weight, ts.minus_weight)
    assert torch.equal(plus_weight, ts.plus_weight)
    for n in (1, 2, 3):
        assert torch.equal(tc.plus(n), ts.plus[:, :, n - 1])
        rows, agents = torch.tensor([7, 0, 7, 3]), torch.tensor([1, 3, 2, 1])
        assert torch.equal(tc.plus_at(n, rows, agents), ts.plus[rows, agents, n - 1])
    # the shifted states are each z_{+n} (z_{-i}) where i counts in j's count, z's elsewhere
    by_i = tc.by_i.bool()  # [10, i, j]
    assert bool(by_i.any()) and not bool(by_i.all())
    for n, spelled in ((-1, ts.minus), *((n, ts.plus[:, :, n - 1]) for n in (1, 2, 3))):
        alt = tc.shifted(n).unsqueeze(1).expand_as(spelled)
        want = torch.where(by_i.unsqueeze(-1), alt, ts.z.unsqueeze(1).expand_as(spelled))
        assert torch.equal(want, spelled)
        rows = torch.tensor([7, 0, 7, 3])
        assert torch.equal(tc.shifted(n, rows), tc.shifted(n)[rows])


def test_sensors_have_no_team_states():
    fmap = make_feature_map(FeatureConfig(kind="sensors"), world=(9.0, 9.0))
    with pytest.raises(ValueError, match=r"gives no team states.*'position_count', 'poi_relative'"):
        fmap.team_states(torch.zeros(1, 2, 2), torch.zeros(1, 2, 8), 1)


def test_the_model_source_reads_the_rollouts_pois_for_poi_relative():
    """A rover-local GP over poi_relative: observe feeds it the features of every world-step
    (the layout repeated over the steps) and the counterfactuals query its x_minus / x_plus."""
    from egr_gp.models.sparse import SparseGPConfig, SparseGPRewardModel
    from egr_gp.shaping.counterfactuals import Rollout
    from egr_gp.shaping.model_counterfactuals import ModelCounterfactuals
    from egr_gp.shaping.stepping_stones import ShapingConfig

    b, t, n = 2, 3, 5
    gen = torch.Generator().manual_seed(2)
    positions = ROVERS.expand(b, t + 1, n, 2) + torch.rand(b, t + 1, n, 2, generator=gen)
    pois = SITES.pois.expand(b, 2, 2)
    layout = Layout(
        pois,
        torch.ones(b, 2),
        SITES.radius.expand(b, 2),
        SITES.coupling.expand(b, 2),
        positions[:, 0],
    )
    rollout = Rollout(positions, torch.rand(b, t, n, 8, generator=gen), torch.rand(b, t), layout)
    features = FeatureConfig(kind="poi_relative")
    model = SparseGPRewardModel(n, 3, SparseGPConfig(fit_every=0, n_inducing=8))
    source = ModelCounterfactuals(
        model, ShapingConfig(), features, max_partners=2, world=(50.0, 50.0)
    )
    source.observe(rollout)
    x, x_minus, _ = _poi_relative()(
        positions[:, 1:].reshape(b * t, n, 2), None, 2, layout=PoiSites.from_layout(layout, t)
    )
    torch.testing.assert_close(model.memory.x, x.transpose(0, 1).double())
    cf = source(rollout)
    want, _ = model.predict(x_minus.transpose(0, 1).double())
    torch.testing.assert_close(cf.g_minus, want.T.reshape(b, t, n))
    rollout.layout = None
    with pytest.raises(ValueError, match="poi_relative.*needs the rollout's layout"):
        source.observe(rollout)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize(
    "cfg",
    [
        FeatureConfig(),
        FeatureConfig(count_radius=9.0, count_cap=2),
        FeatureConfig(kind="sensors"),
        FeatureConfig(kind="poi_relative", coupling_cap=3.0),
        FeatureConfig(kind="poi_occupancy"),
    ],
    ids=["position_count", "capped", "sensors", "poi_relative", "poi_occupancy"],
)
def test_the_states_alone_are_the_first_features_to_the_bit(cfg, dtype):
    """FeatureMap.states (a model's observations) is __call__'s x, computed without the
    counterfactual rows: the same numbers for every map."""
    gen = torch.Generator().manual_seed(4)
    positions = (torch.rand(6, 7, 2, generator=gen, dtype=dtype) * 12).reshape(6, 7, 2)
    obs = torch.rand(6, 7, 8, generator=gen, dtype=dtype)
    sites = PoiSites(
        torch.rand(6, 3, 2, generator=gen, dtype=dtype) * 12,
        torch.full((6, 3), 3.0, dtype=dtype),
        torch.tensor([[2, 1, 3]]).expand(6, 3),
    )
    fmap = make_feature_map(cfg, world=(12.0, 12.0), min_dist=0.5)
    for k in (1, 5):
        want = fmap(positions, obs, k, layout=sites)[0]
        got = fmap.states(positions, obs, k, layout=sites)
        assert got.shape == want.shape and got.dtype == want.dtype and torch.equal(got, want)
        by_class = FEATURE_MAPS[cfg.kind](cfg, world=(12.0, 12.0), min_dist=0.5)
        alone = by_class.states(positions, obs, k, layout=sites)
        assert torch.equal(alone, want)
