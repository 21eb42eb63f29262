"""Rover sensors: hand-placed cases, the quadrant boundary rule, options, and a loop reference."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egr_gp.domain.sensors import quadrant, rover_sensors

import reference as ref


def _t(x):
    return torch.tensor(x, dtype=torch.float64)


def test_hand_placed_values():
    rovers = _t([[5.0, 5.0], [3.0, 5.0], [5.0, 4.5]])
    pois = _t([[8.0, 5.0], [5.0, 9.0]])
    obs = rover_sensors(rovers, pois, _t([2.0, 1.0]))
    # Rover 0: POI east at d=3 (value 2) -> q0; POI north at d=4 -> q1; rover 1 west at d=2 -> q2;
    # rover 2 south at d=0.5, clamped to 1 -> q3.
    torch.testing.assert_close(obs[0], _t([2 / 3, 1 / 4, 0, 0, 0, 0, 1 / 2, 1.0]))
    obs_sq = rover_sensors(rovers, pois, _t([2.0, 1.0]), density="inverse_sq")
    torch.testing.assert_close(obs_sq[0], _t([2 / 9, 1 / 16, 0, 0, 0, 0, 1 / 4, 1.0]))
    assert obs.shape == (3, 8) and (obs >= 0).all()


def test_boundary_rule_each_target_in_exactly_one_quadrant():
    dx = _t([1.0, 0.0, -1.0, 0.0, 0.0, 1.0, -1.0, -1.0, 1.0])
    dy = _t([0.0, 1.0, 0.0, -1.0, 0.0, 1.0, 1.0, -1.0, -1.0])
    # east, north, west, south, own position, then the four diagonals
    assert quadrant(dx, dy).tolist() == [0, 1, 2, 3, 0, 0, 1, 2, 3]


def test_boundary_targets_in_the_sensor_readings():
    rover = _t([[10.0, 10.0]])
    for (px, py), channel in [
        ((12.0, 10.0), 0),
        ((10.0, 12.0), 1),
        ((8.0, 10.0), 2),
        ((10.0, 8.0), 3),
        ((10.0, 10.0), 0),
    ]:
        obs = rover_sensors(rover, _t([[px, py]]), 1.0)
        assert obs[0].nonzero().flatten().tolist() == [channel]
        assert obs[0].sum().item() == pytest.approx(1 / max(math.dist((10, 10), (px, py)), 1.0))


def test_empty_quadrants_read_zero_and_self_is_ignored():
    obs = rover_sensors(_t([[1.0, 1.0]]), _t([[5.0, 5.0]]), 3.0)
    assert obs[0, 4:].abs().sum() == 0  # no other rovers
    assert (obs[0, 1:4] == 0).all()


def test_heading_frame_rotates_quadrants():
    rover = _t([[10.0, 10.0]])
    pois = _t([[10.0, 13.0], [13.0, 10.0]])  # north, east
    north = rover_sensors(rover, pois, _t([1.0, 2.0]), heading=_t([math.pi / 2]))
    # facing north: the north POI is ahead (bearing 0, q0); the east POI is at -90 deg -> q3.
    torch.testing.assert_close(north[0, :4], _t([1 / 3, 0, 0, 2 / 3]), atol=1e-12, rtol=0)
    world = rover_sensors(rover, pois, _t([1.0, 2.0]))
    torch.testing.assert_close(world[0, :4], _t([2 / 3, 1 / 3, 0, 0]))


# A grid of eighths: exact in floats, with many targets exactly on a quadrant boundary.
grid = st.integers(0, 160).map(lambda k: k / 8)


@given(
    st.lists(st.tuples(grid, grid), min_size=1, max_size=5, unique=True),
    st.lists(st.tuples(grid, grid), min_size=1, max_size=4),
    st.sampled_from(["inverse", "inverse_sq"]),
    st.sampled_from([0.5, 1.0]),
    st.booleans(),
    st.integers(0, 2**31),
)
def test_sensors_match_reference(rovers, pois, density, min_dist, use_heading, seed):
    gen = torch.Generator().manual_seed(seed)
    values = (1 + 4 * torch.rand(len(pois), generator=gen, dtype=torch.float64)).tolist()
    heading = (
        (6 * torch.rand(len(rovers), generator=gen, dtype=torch.float64) - 3).tolist()
        if use_heading
        else None
    )
    got = rover_sensors(
        _t(rovers),
        _t(pois),
        _t(values),
        min_dist=min_dist,
        density=density,
        heading=None if heading is None else _t(heading),
    )
    expect = ref.sensors(rovers, pois, values, min_dist=min_dist, density=density, heading=heading)
    # The reference bins atan2's angle in degrees, an independent statement of the same rule
    # (exact on the axes too, where atan2 returns exact multiples of pi/2 only in the world frame).
    torch.testing.assert_close(got, _t(expect), atol=1e-9, rtol=1e-9)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"density": "cube"}, "density must be one of"),
        ({"min_dist": 0.0}, "min_dist must be"),
        ({"heading": _t([0.0, 1.0])}, "heading must have shape"),
        ({"heading": _t([float("nan")])}, "heading must be finite"),
    ],
)
def test_bad_sensor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        rover_sensors(_t([[1.0, 1.0]]), _t([[2.0, 2.0]]), 1.0, **kwargs)
