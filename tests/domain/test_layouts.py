"""Layouts: the uniform draw, concentric geometry, file layouts and their errors."""

from __future__ import annotations

import json
import math
import re

import pytest
import torch
from omegaconf import OmegaConf

from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import (
    MAX_POIS,
    ConcentricLayoutConfig,
    FileLayoutConfig,
    UniformLayoutConfig,
    draw_layout,
    layout_config,
)


def _draw(cfg, batch=1, n=10, world=(30.0, 30.0), seed=0, shared=True):
    return draw_layout(
        cfg,
        batch_size=batch,
        n_rovers=n,
        world=world,
        generator=torch.Generator().manual_seed(seed),
        shared=shared,
    )


def test_uniform_respects_ranges_and_margin():
    cfg = UniformLayoutConfig(
        n_pois=200, radius_range=[2.0, 5.0], value_range=[1.0, 3.0], margin=4.0, coupling=2
    )
    lay = _draw(cfg, world=(30.0, 20.0))
    assert lay.pois.shape == (1, 200, 2) and lay.rover_start.shape == (1, 10, 2)
    assert (lay.pois[..., 0] >= 4).all() and (lay.pois[..., 0] <= 26).all()
    assert (lay.pois[..., 1] >= 4).all() and (lay.pois[..., 1] <= 16).all()
    assert (lay.radius >= 2).all() and (lay.radius <= 5).all() and lay.radius.std() > 0.5
    assert (lay.values >= 1).all() and (lay.values <= 3).all()
    assert (lay.coupling == 2).all() and lay.coupling.dtype == torch.long
    assert (lay.rover_start >= 0).all() and (lay.rover_start[..., 1] <= 20).all()


def test_uniform_same_seed_same_layout():
    a, b = _draw(UniformLayoutConfig(), seed=5), _draw(UniformLayoutConfig(), seed=5)
    assert torch.equal(a.pois, b.pois) and torch.equal(a.rover_start, b.rover_start)
    assert not torch.equal(a.pois, _draw(UniformLayoutConfig(), seed=6).pois)


def test_concentric_geometry():
    cfg = ConcentricLayoutConfig(
        n_inner=5,
        n_outer=7,
        inner_ring_radius=6.0,
        outer_ring_radius=13.0,
        inner_value=5.0,
        outer_value=15.0,
        inner_coupling=3,
        outer_coupling=4,
        obs_radius=2.5,
        start_spread=1.0,
    )
    lay = _draw(cfg, batch=2, n=6)
    r = torch.linalg.vector_norm(lay.pois[0] - 15.0, dim=-1)
    torch.testing.assert_close(r, torch.tensor([6.0] * 5 + [13.0] * 7))
    assert lay.values[0].tolist() == [5.0] * 5 + [15.0] * 7
    assert lay.coupling[0].tolist() == [3] * 5 + [4] * 7
    assert (lay.radius == 2.5).all()
    start_r = torch.linalg.vector_norm(lay.rover_start[0] - 15.0, dim=-1)
    torch.testing.assert_close(start_r, torch.ones(6))
    # evenly spaced: neighbouring inner POIs are 2 r sin(pi / n) apart
    gap = torch.linalg.vector_norm(lay.pois[0, 1] - lay.pois[0, 0])
    assert gap.item() == pytest.approx(2 * 6 * math.sin(math.pi / 5), rel=1e-6)


def test_file_layout_yaml_and_json(tmp_path):
    data = {
        "world": [30, 30],
        "pois": [{"x": 6, "y": 6, "value": 5}, {"x": 24, "y": 6, "radius": 2.0, "coupling": 1}],
        "rovers": [[1, 1], [2, 2], [3, 3]],
    }
    for path in (tmp_path / "l.json", tmp_path / "l.yaml"):
        path.write_text(json.dumps(data))  # JSON is valid YAML too
        lay = _draw(
            FileLayoutConfig(path=str(path), default_radius=3.0, default_coupling=2), batch=2, n=3
        )
        assert lay.pois[1].tolist() == [[6.0, 6.0], [24.0, 6.0]]
        assert lay.values[0].tolist() == [5.0, 1.0]
        assert lay.radius[0].tolist() == [3.0, 2.0]
        assert lay.coupling[0].tolist() == [2, 1]
        assert lay.rover_start[0].tolist() == [[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]


def test_shipped_file_layout_reproduces_the_spec_world():
    env = RoverEnv(
        RoverEnvConfig(
            n_rovers=6, layout=FileLayoutConfig(path="conf/layout_files/four_corners.yaml")
        )
    )
    env.reset(seed=0)
    assert env.pois[0].tolist() == [[6.0, 6.0], [24.0, 6.0], [24.0, 24.0], [6.0, 24.0]]
    assert env.values[0].tolist() == [5.0, 10.0, 3.0, 8.0]
    assert env.positions[0, 0].tolist() == [14.0, 14.0]


@pytest.mark.parametrize(
    "content, n, match",
    [
        (None, 3, "no such file"),
        ("pois: [", 3, "not valid YAML"),
        ("rovers: []", 3, "must be a mapping with a 'pois' list"),
        ("pois: [{x: 1}]", 3, "must be a mapping with at least x and y"),
        ("pois: [{x: 100, y: 1}]", 3, "inside the world"),
        ("pois: [{x: 1, y: 1, radius: -2}]", 3, "radius must be > 0"),
        ("pois: [{x: 1, y: 1, coupling: 0}]", 3, "coupling must be an integer >= 1"),
        ("pois: [{x: 1, y: 1}]\nrovers: [[1, 1]]", 3, "one start position per rover"),
        ("world: [10, 10]\npois: [{x: 1, y: 1}]", 3, "does not match the environment's world"),
    ],
)
def test_file_layout_errors(tmp_path, content, n, match):
    path = tmp_path / "bad.yaml"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ValueError, match=match):
        _draw(FileLayoutConfig(path=str(path)), n=n)


def test_layout_config_from_a_mapping_and_an_omegaconf_node_converted_first():
    assert layout_config({"kind": "concentric", "n_inner": 4}) == ConcentricLayoutConfig(n_inner=4)
    node = OmegaConf.create({"kind": "uniform", "radius_range": [1.0, 2.0]})
    # the domain reads plain data only: an OmegaConf node is converted by its caller
    with pytest.raises(TypeError, match="an OmegaConf node: OmegaConf.to_object"):
        layout_config(node)
    plain = OmegaConf.to_container(node, resolve=True)
    assert layout_config(plain) == UniformLayoutConfig(radius_range=[1.0, 2.0])


def test_layout_kind_must_match_its_config_class():
    with pytest.raises(
        ValueError,
        match="layout.kind is 'concentric' but the layout config is a UniformLayoutConfig",
    ):
        layout_config(UniformLayoutConfig(kind="concentric"))


@pytest.mark.parametrize(
    "cfg, field",
    [
        (UniformLayoutConfig(n_pois=200_000), "layout.n_pois"),
        (UniformLayoutConfig(n_pois=MAX_POIS + 1), "layout.n_pois"),
        (ConcentricLayoutConfig(n_inner=6, n_outer=200_000), "layout.n_inner + layout.n_outer"),
    ],
)
def test_layouts_hold_at_most_max_pois(cfg, field):
    """200,000 POIs were accepted and the run stalled after its first evaluation."""
    with pytest.raises(ValueError, match=rf"^{re.escape(field)} must be in \[1, {MAX_POIS}\]"):
        _draw(cfg)


def test_a_layout_of_max_pois_is_drawn():
    assert _draw(UniformLayoutConfig(n_pois=MAX_POIS)).n_pois == MAX_POIS
    assert _draw(ConcentricLayoutConfig(n_inner=MAX_POIS - 6, n_outer=6)).n_pois == MAX_POIS


def test_a_layout_file_beyond_max_pois_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "many.json"  # the count is checked after reading, YAML or JSON alike
    path.write_text(json.dumps({"pois": [{"x": 1, "y": 1}] * (MAX_POIS + 1)}))
    with pytest.raises(ValueError, match=rf"{re.escape(str(path))}: 'pois' must list at most"):
        _draw(FileLayoutConfig(path=str(path)))
