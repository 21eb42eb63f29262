"""The pure reward functions: the spec's worked numbers, a loop reference, invariants, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egr_gp.domain import rewards as R
from egr_gp.domain import scoring

import reference as ref

# ---------------------------------------------------------------------------------------------
# The worked numbers of docs/domain.md ("Worked numbers")
# ---------------------------------------------------------------------------------------------

POIS = [(6, 6), (24, 6), (24, 24), (6, 24)]
VALUES = [5.0, 10.0, 3.0, 8.0]
START = [(14, 14), (15, 14), (16, 14), (14, 16), (15, 16), (16, 16)]
COUPLING_1 = [
    START,
    [(10, 10), (19, 10), (16, 14), (10, 20), (12, 19), (20, 20)],
    [(7, 7), (22, 7), (16, 14), (8, 22), (9, 22), (21, 21)],
    [(6.5, 6), (23, 7), (16, 14), (6, 22), (7, 23), (21, 21)],
    [(8, 8), (23, 7), (16, 14), (6, 21.5), (6.25, 23.75), (21, 21)],
]
COUPLING_3 = [
    START,
    [(10, 10), (11, 10), (20, 10), (18, 12), (19, 12), (10, 20)],
    [(8, 8), (8, 7), (22, 8), (21, 9), (21, 10), (7, 23)],
    [(6, 7), (7.5, 5), (23, 7), (23, 7), (22, 8), (10, 20)],
    [(6, 7), (7, 5), (24, 7), (25, 6), (24, 4.5), (15, 15)],
]


def _t(x):
    return torch.tensor(x, dtype=torch.float64)


def test_worked_numbers_coupling_1():
    traj = _t(COUPLING_1)
    g = R.episode_reward(traj, _t(POIS), _t(VALUES), 3.0, 1)
    assert g.item() == pytest.approx(5 + 10 / np.sqrt(2) + 8, abs=1e-6)
    assert g.item() == pytest.approx(20.0711, abs=1e-4)
    d = R.difference_rewards(traj, _t(POIS), _t(VALUES), 3.0, 1)
    torch.testing.assert_close(d, _t([5, 10 / np.sqrt(2), 0, 0, 4, 0]), atol=1e-6, rtol=0)


def test_worked_numbers_coupling_3():
    traj = _t(COUPLING_3)
    g = R.episode_reward(traj, _t(POIS), _t(VALUES), 3.0, 3)
    assert g.item() == pytest.approx(8.5714, abs=1e-4)
    d = R.difference_rewards(traj, _t(POIS), _t(VALUES), 3.0, 3)
    torch.testing.assert_close(
        d, torch.tensor([0, 0, 1, 1, 1, 0.0], dtype=torch.float64) * g, atol=1e-6, rtol=0
    )
    dpp = R.dpp_rewards(traj, _t(POIS), _t(VALUES), 3.0, 3, max_partners=5)
    assert dpp.shape == (6, 5)
    torch.testing.assert_close(
        dpp[:, 0], _t([4.3934, 3.9181, 1.4286, 1.4286, 0, 0]), atol=1e-4, rtol=0
    )
    assert dpp[5, 1].item() == pytest.approx(2.8284, abs=1e-4)
    # ...and to 1e-6 against the loop reference on the same trajectory.
    for i in range(6):
        for n in range(1, 6):
            expect = ref.dpp_reward(COUPLING_3, i, n, POIS, VALUES, [3.0] * 4, [3] * 4)
            assert dpp[i, n - 1].item() == pytest.approx(expect, abs=1e-6)


def test_numpy_inputs_and_scalars_give_tensors():
    traj = np.array(COUPLING_1, dtype=np.float64)
    g = R.episode_reward(traj, np.array(POIS, dtype=np.float64), np.array(VALUES), 3.0, np.int64(1))
    assert isinstance(g, torch.Tensor) and g.dtype == torch.float64
    assert g.item() == pytest.approx(20.0711, abs=1e-4)


# ---------------------------------------------------------------------------------------------
# Against the loop reference on random worlds (ties, d = 0, d exactly at the radius)
# ---------------------------------------------------------------------------------------------

# Integer and half-integer coordinates on a small grid make ties, rovers on POIs (d = 0) and
# distances exactly equal to the radius (axis-aligned, 3-4-5) frequent; all are exact in floats.
coord = st.integers(0, 16).map(lambda k: k / 2)
point = st.tuples(coord, coord)


@st.composite
def worlds(draw, max_steps=3):
    n = draw(st.integers(1, 5))
    p = draw(st.integers(1, 4))
    steps = draw(st.integers(1, max_steps))
    traj = [draw(st.lists(point, min_size=n, max_size=n)) for _ in range(steps + 1)]
    pois = draw(st.lists(point, min_size=p, max_size=p))
    values = draw(st.lists(st.sampled_from([0.0, 1.0, 2.5, 7.0]), min_size=p, max_size=p))
    radii = draw(
        st.lists(st.sampled_from([0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 5.0]), min_size=p, max_size=p)
    )
    couplings = draw(st.lists(st.integers(1, n + 1), min_size=p, max_size=p))
    kw = {
        "min_dist": draw(st.sampled_from([0.5, 1.0, 2.0])),
        "score": draw(st.sampled_from(["mean_closest", "closest_sq"])),
    }
    return traj, pois, values, radii, couplings, kw


def _args(pois, values, radii, couplings):
    return _t(pois), _t(values), _t(radii), torch.tensor(couplings)


@given(worlds())
def test_poi_scores_match_reference(world):
    traj, pois, values, radii, couplings, kw = world
    state = traj[-1]
    got = R.poi_scores(_t(state), *_args(pois, values, radii, couplings), **kw)
    expect = [
        ref.poi_score(state, *a, **kw) for a in zip(pois, values, radii, couplings, strict=True)
    ]
    torch.testing.assert_close(got, _t(expect), atol=1e-9, rtol=1e-9)


@given(worlds(), st.booleans())
def test_episode_d_dpp_match_reference(world, include_start):
    traj, pois, values, radii, couplings, kw = world
    n_rovers = len(traj[0])
    args = _args(pois, values, radii, couplings)
    g = R.episode_reward(_t(traj), *args, include_start=include_start, **kw)
    d = R.difference_rewards(_t(traj), *args, include_start=include_start, **kw)
    max_n = n_rovers + 1
    dpp = R.dpp_rewards(_t(traj), *args, max_n, include_start=include_start, **kw)
    ref_args = (pois, values, radii, couplings)
    assert g.item() == pytest.approx(
        ref.episode_reward(traj, *ref_args, include_start=include_start, **kw), abs=1e-9
    )
    for i in range(n_rovers):
        assert d[i].item() == pytest.approx(
            ref.difference_reward(traj, i, *ref_args, include_start=include_start, **kw), abs=1e-9
        )
        for n in range(1, max_n + 1):
            assert dpp[i, n - 1].item() == pytest.approx(
                ref.dpp_reward(traj, i, n, *ref_args, include_start=include_start, **kw), abs=1e-9
            )


@given(worlds())
def test_step_forms_match_reference(world):
    traj, pois, values, radii, couplings, kw = world
    state = traj[-1]
    n_rovers = len(state)
    args = _args(pois, values, radii, couplings)
    ref_args = (pois, values, radii, couplings)
    d = R.step_difference_rewards(_t(state), *args, **kw)
    dpp = R.step_dpp_rewards(_t(state), *args, n_rovers, **kw)
    g = ref.system_reward(state, *ref_args, **kw)
    for i in range(n_rovers):
        without = [p for j, p in enumerate(state) if j != i]
        assert d[i].item() == pytest.approx(
            g - ref.system_reward(without, *ref_args, **kw), abs=1e-9
        )
        for n in range(1, n_rovers + 1):
            plus = ref.system_reward(state + [state[i]] * n, *ref_args, **kw)
            assert dpp[i, n - 1].item() == pytest.approx((plus - g) / n, abs=1e-9)


@given(worlds())
def test_counterfactual_scores_are_per_poi_reference(world):
    traj, pois, values, radii, couplings, kw = world
    state = traj[-1]
    n_rovers = len(state)
    cf = R.counterfactual_poi_scores(
        _t(state), *_args(pois, values, radii, couplings), max_partners=2, **kw
    )
    assert cf.removed.shape == (n_rovers, len(pois)) and cf.added.shape == (n_rovers, 2, len(pois))
    for k, a in enumerate(zip(pois, values, radii, couplings, strict=True)):
        for i in range(n_rovers):
            without = [p for j, p in enumerate(state) if j != i]
            assert cf.removed[i, k].item() == pytest.approx(
                ref.poi_score(without, *a, **kw), abs=1e-9
            )
            for n in (1, 2):
                plus = state + [state[i]] * n
                assert cf.added[i, n - 1, k].item() == pytest.approx(
                    ref.poi_score(plus, *a, **kw), abs=1e-9
                )


# ---------------------------------------------------------------------------------------------
# Invariants
# ---------------------------------------------------------------------------------------------


def _random_world(gen, batch=(), n=6, p=5, steps=4, coupling=None):
    traj = 12 * torch.rand(*batch, steps + 1, n, 2, generator=gen, dtype=torch.float64)
    pois = 12 * torch.rand(*batch, p, 2, generator=gen, dtype=torch.float64)
    values = 1 + 4 * torch.rand(*batch, p, generator=gen, dtype=torch.float64)
    radius = 2 + 3 * torch.rand(*batch, p, generator=gen, dtype=torch.float64)
    if coupling is None:
        coupling = torch.randint(1, n + 2, (*batch, p), generator=gen)
    return traj, pois, values, radius, coupling


@pytest.mark.parametrize("score", ["mean_closest", "closest_sq"])
def test_rewards_non_negative(score):
    gen = torch.Generator().manual_seed(1)
    traj, *args = _random_world(gen, batch=(64,))
    assert (R.episode_reward(traj, *args, score=score) >= 0).all()
    assert (R.difference_rewards(traj, *args, score=score) >= -1e-12).all()
    assert (R.dpp_rewards(traj, *args, 5, score=score) >= -1e-12).all()
    assert (R.step_difference_rewards(traj[:, -1], *args, score=score) >= -1e-12).all()
    assert (R.step_dpp_rewards(traj[:, -1], *args, 5, score=score) >= -1e-12).all()


def test_permuting_rovers_permutes_d_and_dpp():
    gen = torch.Generator().manual_seed(2)
    traj, *args = _random_world(gen, batch=(32,))
    perm = torch.randperm(traj.shape[-2], generator=gen)
    d = R.difference_rewards(traj, *args)
    d_perm = R.difference_rewards(traj[..., perm, :], *args)
    torch.testing.assert_close(d_perm, d[..., perm])
    dpp = R.dpp_rewards(traj, *args, 4)
    torch.testing.assert_close(R.dpp_rewards(traj[..., perm, :], *args, 4), dpp[..., perm, :])
    torch.testing.assert_close(
        R.episode_reward(traj[..., perm, :], *args), R.episode_reward(traj, *args)
    )


def test_adding_a_rover_never_lowers_g():
    gen = torch.Generator().manual_seed(3)
    traj, *args = _random_world(gen, batch=(128,))
    extra = 12 * torch.rand(128, traj.shape[-3], 1, 2, generator=gen, dtype=torch.float64)
    more = torch.cat([traj, extra], dim=-2)
    assert (R.episode_reward(more, *args) >= R.episode_reward(traj, *args) - 1e-12).all()
    state, more_state = traj[:, -1], more[:, -1]
    assert (R.system_reward(more_state, *args) >= R.system_reward(state, *args) - 1e-12).all()


def test_batched_equals_per_world():
    gen = torch.Generator().manual_seed(4)
    traj, pois, values, radius, coupling = _random_world(gen, batch=(3, 4))
    batched = R.dpp_rewards(traj, pois, values, radius, coupling, 3)
    d_batched = R.difference_rewards(traj, pois, values, radius, coupling)
    for a in range(3):
        for b in range(4):
            one = (pois[a, b], values[a, b], radius[a, b], coupling[a, b])
            torch.testing.assert_close(batched[a, b], R.dpp_rewards(traj[a, b], *one, 3))
            torch.testing.assert_close(d_batched[a, b], R.difference_rewards(traj[a, b], *one))


def test_shared_pois_broadcast_over_batch():
    gen = torch.Generator().manual_seed(5)
    traj, pois, values, radius, coupling = _random_world(gen, batch=(8,))
    shared = (pois[0], values[0], radius[0], coupling[0])
    expanded = tuple(x.expand(8, *x.shape) for x in shared)
    torch.testing.assert_close(R.dpp_rewards(traj, *shared, 3), R.dpp_rewards(traj, *expanded, 3))


def test_coupling_above_rover_count_scores_zero():
    pos = _t([[1.0, 1.0], [1.5, 1.0]])
    assert R.system_reward(pos, _t([[1.0, 1.2]]), 5.0, 3.0, 3).item() == 0.0
    assert R.system_reward(pos, _t([[1.0, 1.2]]), 5.0, 3.0, 2).item() > 0.0
    # ...but one partner more makes it observable, and D++ sees exactly that.
    dpp = R.step_dpp_rewards(pos, _t([[1.0, 1.2]]), 5.0, 3.0, 3, max_partners=2)
    assert (dpp[:, 0] > 0).all()


def test_radius_is_strict_and_min_dist_clamps():
    poi = _t([[0.0, 0.0]])
    at_radius = _t([[3.0, 0.0]])
    assert R.system_reward(at_radius, poi, 1.0, 3.0, 1).item() == 0.0
    assert R.system_reward(_t([[2.999, 0.0]]), poi, 1.0, 3.0, 1).item() == pytest.approx(1 / 2.999)
    on_top = _t([[0.0, 0.0]])
    assert R.system_reward(on_top, poi, 2.0, 3.0, 1, min_dist=0.5).item() == pytest.approx(4.0)
    assert R.system_reward(
        on_top, poi, 2.0, 3.0, 1, score="closest_sq", min_dist=0.5
    ).item() == pytest.approx(8.0)


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------

GOOD = dict(
    positions=_t([[1.0, 1.0], [2.0, 2.0]]),
    pois=_t([[1.0, 2.0]]),
    values=1.0,
    radius=3.0,
    coupling=1,
)


def _call(**change):
    a = {**GOOD, **change}
    kw = {k: a.pop(k) for k in ("min_dist", "score") if k in a}
    return R.poi_scores(a["positions"], a["pois"], a["values"], a["radius"], a["coupling"], **kw)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"positions": _t([1.0, 2.0])}, "positions must have shape"),
        ({"positions": _t([[1.0, 2.0, 3.0]])}, "positions must have shape"),
        ({"pois": _t([[1.0], [2.0]])}, "pois must have shape"),
        ({"positions": _t([[float("nan"), 1.0]])}, "positions must be finite"),
        ({"positions": _t([[float("inf"), 1.0]])}, "positions must be finite"),
        ({"pois": _t([[float("nan"), 1.0]])}, "pois must be finite"),
        ({"coupling": 0}, "coupling must be >= 1"),
        ({"coupling": 1.5}, "coupling must be a whole number"),
        ({"radius": 0.0}, "radius must be > 0"),
        ({"radius": -1.0}, "radius must be > 0"),
        ({"values": -1.0}, "values must be >= 0"),
        (
            {"values": _t([1.0, 2.0, 3.0])},
            "values must be a scalar or have a last dimension of P = 1",
        ),
        ({"min_dist": 0.0}, "min_dist must be a finite number > 0"),
        ({"min_dist": -1.0}, "min_dist must be a finite number > 0"),
        ({"score": "mean"}, "score must be one of"),
        (
            {
                "pois": torch.zeros(3, 1, 2, dtype=torch.float64),
                "positions": torch.zeros(2, 2, 2, dtype=torch.float64),
            },
            "batch dimensions do not broadcast",
        ),
    ],
)
def test_bad_input_names_the_argument(change, match):
    with pytest.raises(ValueError, match=match):
        _call(**change)


def test_bad_trajectory_and_partners():
    traj = _t(COUPLING_1)
    args = (_t(POIS), _t(VALUES), 3.0, 1)
    with pytest.raises(ValueError, match="trajectory must have shape"):
        R.episode_reward(traj[0], *args)
    with pytest.raises(ValueError, match="T\\+1 >= 2"):
        R.episode_reward(traj[:1], *args)
    assert R.episode_reward(traj[:1], *args, include_start=True).item() == 0.0
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="max_partners must be an integer >= 1"):
            R.dpp_rewards(traj, *args, bad)


@pytest.mark.parametrize("score", ["mean_closest", "closest_sq"])
@pytest.mark.parametrize("spread", [4.0, 40.0])  # most POIs active / most POIs inactive
def test_sparse_and_dense_kernels_agree(score, spread):
    gen = torch.Generator().manual_seed(6)
    traj, pois, values, radius, coupling = _random_world(gen, batch=(16,), n=7, p=9)
    traj = traj * spread / 12
    pois = pois * spread / 12
    d = scoring.rover_poi_distances(traj[:, -1], pois)
    args = (d, values, radius, coupling, 1.0, score)
    active = (d < radius.unsqueeze(-1)).any(-1).float().mean().item()
    assert (active > 0.5) == (spread == 4.0)  # each path is really taken
    fast = scoring.counterfactual_scores(*args, removed=True, max_partners=6)
    dense = scoring.counterfactual_dense(*args, removed=True, max_partners=6)
    torch.testing.assert_close(fast.base, dense.base)
    torch.testing.assert_close(fast.removed, dense.removed)
    torch.testing.assert_close(fast.added.full(), dense.added.full())
