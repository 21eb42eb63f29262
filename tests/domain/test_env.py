"""The batched environment: seeding, clamping, consistency with the pure functions, bad input."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from egr_gp.domain import rewards as R
from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import ConcentricLayoutConfig, FileLayoutConfig, UniformLayoutConfig
from egr_gp.domain.sensors import rover_sensors


def _rollout(env: RoverEnv, seed: int, steps: int | None = None):
    gen = torch.Generator().manual_seed(seed)
    outs = []
    for _ in range(steps or env.config.episode_length):
        outs.append(
            env.step(2.5 * torch.rand(env.batch_size, env.n_rovers, 2, generator=gen) - 1.25)
        )
    return outs


def test_same_seed_same_world_and_trajectory():
    a, b = RoverEnv(batch_size=4, episode_length=10), RoverEnv(batch_size=4, episode_length=10)
    oa, ob = a.reset(seed=7), b.reset(seed=7)
    torch.testing.assert_close(oa, ob)
    for name in ("pois", "values", "radius", "coupling", "positions"):
        torch.testing.assert_close(getattr(a, name), getattr(b, name))
    ra, rb = _rollout(a, 1), _rollout(b, 1)
    torch.testing.assert_close(a.trajectory, b.trajectory)
    torch.testing.assert_close(ra[-1].objective, rb[-1].objective)
    c = RoverEnv(batch_size=4, episode_length=10)
    c.reset(seed=8)
    assert not torch.equal(c.pois, a.pois)


def test_layout_kept_across_resets_unless_redrawn():
    env = RoverEnv(batch_size=2, episode_length=3)
    env.reset(seed=0)
    pois = env.pois.clone()
    _rollout(env, 0)
    env.reset()
    torch.testing.assert_close(env.pois, pois)
    torch.testing.assert_close(env.positions, env.layout.rover_start)
    redraw = RoverEnv(batch_size=2, episode_length=3, redraw_layout=True)
    redraw.reset(seed=0)
    torch.testing.assert_close(redraw.pois, pois)
    redraw.reset()
    assert not torch.equal(redraw.pois, pois)


def test_shared_and_per_world_layouts():
    shared = RoverEnv(batch_size=3)
    shared.reset(seed=0)
    assert torch.equal(shared.pois[0], shared.pois[2])
    own = RoverEnv(batch_size=3, shared_layout=False)
    own.reset(seed=0)
    assert not torch.equal(own.pois[0], own.pois[2])


def test_actions_clipped_and_positions_clamped():
    cfg = RoverEnvConfig(
        n_rovers=3,
        max_step=0.5,
        episode_length=40,
        world_width=10.0,
        world_height=8.0,
        layout=UniformLayoutConfig(n_pois=2),
    )
    env = RoverEnv(cfg, batch_size=2)
    env.reset(seed=3)
    start = env.positions.clone()
    env.step(torch.tensor([[[3.0, -0.2], [-7.0, 0.0], [0.0, 0.0]]] * 2))
    torch.testing.assert_close(
        env.positions - start,
        torch.tensor([[[0.5, -0.1], [-0.5, 0.0], [0.0, 0.0]]] * 2).clamp(
            min=-start, max=torch.tensor([10.0, 8.0]) - start
        ),
    )
    for _ in range(30):
        env.step(torch.full((2, 3, 2), 5.0))
    torch.testing.assert_close(env.positions, torch.tensor([10.0, 8.0]).expand(2, 3, 2))
    env.step(torch.full((2, 3, 2), -1.0))
    torch.testing.assert_close(env.positions, torch.tensor([9.5, 7.5]).expand(2, 3, 2))


@pytest.mark.parametrize("score", ["mean_closest", "closest_sq"])
@pytest.mark.parametrize("coupling", [1, 3, 11])
def test_step_matches_pure_functions(score, coupling):
    env = RoverEnv(
        batch_size=8,
        episode_length=12,
        score=score,
        dtype=torch.float64,
        layout=UniformLayoutConfig(coupling=coupling, n_pois=6),
        shared_layout=False,
    )
    obs0 = env.reset(seed=coupling)
    args = (env.pois, env.values, env.radius, env.coupling)
    torch.testing.assert_close(obs0, rover_sensors(env.positions, env.pois, env.values))
    # Drive rovers toward POI 0 so that coupling is sometimes met.
    for t in range(12):
        target = env.pois[:, :1] + 0.5 * torch.randn(
            8, env.n_rovers, 2, generator=torch.Generator().manual_seed(t), dtype=torch.float64
        )
        out = env.step(target - env.positions)
        torch.testing.assert_close(out.obs, rover_sensors(env.positions, env.pois, env.values))
        torch.testing.assert_close(out.reward, R.system_reward(env.positions, *args, score=score))
        torch.testing.assert_close(
            out.objective, R.episode_reward(env.trajectory[:, : t + 2], *args, score=score)
        )
    assert out.done.all()
    if coupling == 11:  # more than the 10 rovers: nothing can ever be observed
        assert (out.objective == 0).all()
    else:
        assert (out.objective > 0).any()
    torch.testing.assert_close(
        env.difference_rewards(), R.difference_rewards(env.trajectory, *args, score=score)
    )
    torch.testing.assert_close(
        env.dpp_rewards(), R.dpp_rewards(env.trajectory, *args, 9, score=score)
    )


def test_include_start_counts_start_positions(tmp_path):
    layout = tmp_path / "start_on_poi.yaml"
    layout.write_text("pois: [{x: 6, y: 6, value: 5}]\nrovers: [[6, 6], [20, 20]]\n")
    for include_start, expect in ((True, 5.0), (False, 5.0 / math.sqrt(2))):
        cfg = RoverEnvConfig(
            n_rovers=2,
            episode_length=2,
            include_start=include_start,
            layout=FileLayoutConfig(path=str(layout), default_coupling=1),
        )
        env = RoverEnv(cfg)
        env.reset(seed=0)
        env.step(torch.tensor([[[1.0, 1.0], [0.0, 0.0]]]))  # rover 0 leaves the POI...
        out = env.step(torch.tensor([[[1.0, 1.0], [0.0, 0.0]]]))  # ...and keeps going
        assert out.objective.item() == pytest.approx(expect)


def test_heading_frame_follows_motion():
    env = RoverEnv(
        batch_size=1, n_rovers=2, sensor_frame="heading", layout=UniformLayoutConfig(n_pois=3)
    )
    env.reset(seed=0)
    env.step(torch.tensor([[[0.0, 1.0], [-1.0, 0.0]]]))
    moved = env.trajectory[0, 1] - env.trajectory[0, 0]
    expect = torch.atan2(moved[:, 1], moved[:, 0])
    torch.testing.assert_close(env.heading[0], expect)
    obs = env.step(torch.zeros(1, 2, 2)).obs  # standing still keeps the heading
    torch.testing.assert_close(env.heading[0], expect)
    torch.testing.assert_close(
        obs, rover_sensors(env.positions, env.pois, env.values, heading=env.heading)
    )


def test_done_and_step_after_done():
    env = RoverEnv(batch_size=2, episode_length=3)
    env.reset(seed=0)
    dones = [bool(o.done.all()) for o in _rollout(env, 0)]
    assert dones == [False, False, True]
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(torch.zeros(2, 10, 2))


def test_bad_actions():
    env = RoverEnv(batch_size=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \[B, N, 2\]"):
        env.step(torch.zeros(2, 9, 2))
    # NaN is found without a host sync per step: at the episode's last step (or on request)
    env = RoverEnv(batch_size=2, episode_length=3)
    env.reset(seed=0)
    env.step(torch.zeros(2, 10, 2))
    env.check_finite_actions()  # fine so far
    env.step(torch.full((2, 10, 2), float("nan")))
    with pytest.raises(ValueError, match="actions must not be NaN"):
        env.check_finite_actions()
    with pytest.raises(ValueError, match="actions must not be NaN"):
        env.step(torch.zeros(2, 10, 2))  # the last step
    # +-inf are clipped to the action bounds like any other value
    env.reset()
    start = env.positions.clone()
    out = env.step(torch.full((2, 10, 2), float("inf")))
    torch.testing.assert_close(env.positions, (start + 1).clamp(0, 30))
    assert torch.isfinite(out.obs).all()


@pytest.mark.parametrize(
    "change, match",
    [
        ({"n_rovers": 0}, "env.n_rovers must be an integer >= 1"),
        ({"episode_length": 0}, "env.episode_length must be an integer >= 1"),
        ({"max_step": 0.0}, "env.max_step must be a finite number > 0"),
        ({"min_dist": -1.0}, "env.min_dist must be a finite number > 0"),
        ({"world_width": float("inf")}, "env.world_width must be a finite number > 0"),
        ({"score": "max"}, "env.score must be one of"),
        ({"sensor_density": "cube"}, "env.sensor_density must be one of"),
        ({"sensor_frame": "polar"}, "env.sensor_frame must be one of"),
        ({"layout": UniformLayoutConfig(coupling=0)}, "layout.coupling must be >= 1"),
        ({"layout": UniformLayoutConfig(n_pois=0)}, r"layout.n_pois must be in \[1, 10000\]"),
        ({"layout": UniformLayoutConfig(radius_range=[0.0, 2.0])}, "layout.radius_range"),
        ({"layout": UniformLayoutConfig(radius_range=[3.0, 2.0])}, "layout.radius_range"),
        ({"layout": ConcentricLayoutConfig(outer_ring_radius=20.0)}, "layout.outer_ring_radius"),
        ({"layout": {"kind": "spiral"}}, "layout.kind must be one of"),
        ({"layout": {"kind": "uniform", "n_poi": 3}}, "layout \\(uniform\\)"),
    ],
)
def test_bad_config_names_the_field(change, match):
    with pytest.raises(ValueError, match=match):
        RoverEnv(dataclasses.replace(RoverEnvConfig(), **change))


def test_bad_batch_size():
    with pytest.raises(ValueError, match="batch_size must be an integer >= 1"):
        RoverEnv(batch_size=0)
