"""The layout registry: a layout of one's own by a config dataclass, a draw and one call."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
import torch

from egr_gp.domain import layout_files, layouts
from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import (
    LAYOUTS,
    ConcentricLayoutConfig,
    FileLayoutConfig,
    Layout,
    UniformLayoutConfig,
    draw_layout,
    layout_config,
    poi_extent,
    register_layout,
    require,
)


@dataclass
class LineConfig:
    kind: str = "test_line"
    n_pois: int = 4
    value: float = 2.0
    coupling: int = 2


def _draw_line(cfg, draws, n_rovers, world, generator):
    """POIs evenly spaced on the horizontal mid-line; rovers at random (from ``generator``)."""
    x = torch.linspace(2.0, world[0] - 2.0, cfg.n_pois, dtype=torch.float64)
    pois = torch.stack([x, torch.full_like(x, world[1] / 2)], dim=-1).expand(draws, -1, -1)
    values = torch.full((draws, cfg.n_pois), cfg.value, dtype=torch.float64)
    radius = torch.full((draws, cfg.n_pois), 3.0, dtype=torch.float64)
    coupling = torch.full((draws, cfg.n_pois), cfg.coupling, dtype=torch.long)
    wh = torch.tensor(world, dtype=torch.float64)
    start = wh * torch.rand(draws, n_rovers, 2, generator=generator, dtype=torch.float64)
    return Layout(pois, values, radius, coupling, start)


def _validate_line(cfg, *, n_rovers, world):
    require(cfg.n_pois >= 1, "layout.n_pois", ">= 1", cfg.n_pois)


@pytest.fixture
def line():
    spec = register_layout("test_line", config=LineConfig, draw=_draw_line, validate=_validate_line)
    yield spec
    del LAYOUTS["test_line"]


def test_the_shipped_kinds_are_registered_with_their_configs():
    assert {k: s.config for k, s in LAYOUTS.items() if not k.startswith("test_")} == {
        "uniform": UniformLayoutConfig,
        "concentric": ConcentricLayoutConfig,
        "file": FileLayoutConfig,
    }


def test_a_registered_layout_is_drawn_validated_and_counted(line):
    lay = draw_layout(
        {"kind": "test_line", "n_pois": 5},
        batch_size=3,
        n_rovers=4,
        world=(20.0, 10.0),
        generator=torch.Generator().manual_seed(0),
    )
    assert lay.pois.shape == (3, 5, 2) and lay.pois.dtype == torch.float32
    torch.testing.assert_close(lay.pois[0, :, 0], torch.tensor([2.0, 6.0, 10.0, 14.0, 18.0]))
    assert bool((lay.pois[..., 1] == 5.0).all()) and lay.max_coupling == 2
    # shared: one draw of the rover starts broadcast to the three worlds
    assert torch.equal(lay.rover_start[0], lay.rover_start[2])
    # the default extent: one draw's POIs and the sum of their values
    assert poi_extent(LineConfig(n_pois=3), n_rovers=4, world=(20.0, 10.0)) == (3, 6.0)
    with pytest.raises(ValueError, match="layout.n_pois must be >= 1, got 0"):
        draw_layout(
            LineConfig(n_pois=0),
            batch_size=1,
            n_rovers=4,
            world=(20.0, 10.0),
            generator=torch.Generator(),
        )


def test_a_registered_layout_runs_in_the_environment(line):
    env = RoverEnv(RoverEnvConfig(n_rovers=3, layout=LineConfig()), batch_size=2)
    env.reset(seed=0)
    assert env.pois.shape == (2, 4, 2)
    assert isinstance(env.config.layout, LineConfig)


def test_registration_refuses_a_config_without_its_kind_and_a_second_registration(line):
    @dataclass
    class Unnamed:
        n_pois: int = 1

    with pytest.raises(ValueError, match="needs a field `kind: str = 'other'`"):
        register_layout("other", config=Unnamed, draw=_draw_line)
    with pytest.raises(ValueError, match="'test_line' is already registered"):
        register_layout("test_line", config=LineConfig, draw=_draw_line)
    with pytest.raises(ValueError, match="layout.kind must be one of .*'test_line'.*got 'ring'"):
        layout_config({"kind": "ring"})


def test_a_draw_of_the_wrong_shape_is_named_where_it_is_made():
    def bad(cfg, draws, n_rovers, world, generator):
        lay = _draw_line(cfg, draws, n_rovers, world, generator)
        return Layout(lay.pois, lay.values, lay.radius, lay.coupling, lay.rover_start[:, :1])

    register_layout("test_line", config=LineConfig, draw=bad)
    try:
        with pytest.raises(ValueError, match=r"'test_line': draw returned rover_start of shape"):
            draw_layout(
                LineConfig(),
                batch_size=1,
                n_rovers=3,
                world=(9.0, 9.0),
                generator=torch.Generator(),
            )
    finally:
        del LAYOUTS["test_line"]


def test_relative_layout_paths_are_looked_up_in_the_added_directories(tmp_path, monkeypatch):
    (tmp_path / "mine.yaml").write_text("pois:\n  - {x: 1, y: 2, value: 4}\n")
    monkeypatch.chdir(tmp_path.parent)
    monkeypatch.setattr(layout_files, "_LAYOUT_DIRS", [])
    with pytest.raises(ValueError, match="no such file: mine.yaml \\(searched the working"):
        poi_extent(FileLayoutConfig(path="mine.yaml"), n_rovers=2, world=(10.0, 10.0))
    layouts.add_layout_dir(tmp_path)
    layouts.add_layout_dir(tmp_path)  # once only
    assert layouts.layout_dirs() == (tmp_path,)
    assert poi_extent(FileLayoutConfig(path="mine.yaml"), n_rovers=2, world=(10.0, 10.0)) == (
        1,
        4.0,
    )
