"""World layouts: where the POIs are, what they are worth, and where the rovers start.

Three kinds ship, each a config dataclass (usable as a Hydra structured config) and one function
that draws a :class:`Layout` from it, registered by kind (:func:`register_layout`,
:mod:`egr_gp.domain.layout_registry`, which is also how a layout of the user's own is added):

* ``uniform``: POIs and rover starts placed uniformly at random (the paper's first experiment);
  radius and value drawn per POI from ranges (equal bounds give a constant).
* ``concentric``: an inner and an outer ring of POIs with their own value and coupling, rovers
  starting at the centre (the paper's second experiment).
* ``file``: a YAML or JSON file listing the POIs (and optionally the rover starts),
  :mod:`egr_gp.domain.layout_files`.

Every layout holds at most :data:`MAX_POIS` POIs.

Drawing is deterministic given the ``torch.Generator``: same seed, same world. With
``shared=True`` one layout is drawn and broadcast to all B worlds (B rollouts of the same task,
what REINFORCE needs); with ``shared=False`` each world gets its own draw.

Shapes: B worlds, N rovers, P POIs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

from egr_gp.domain.layout_files import FileLayoutConfig, add_layout_dir, layout_dirs
from egr_gp.domain.layout_registry import (
    LAYOUTS,
    MAX_POIS,
    Layout,
    LayoutSpec,
    concatenate,
    draw_layout,
    layout_config,
    layout_kinds,
    layout_spec,
    poi_extent,
    register_layout,
    require,
    validate_layout_config,
)

__all__ = [
    "LAYOUTS",
    "MAX_POIS",
    "ROVER_STARTS",
    "ConcentricLayoutConfig",
    "FileLayoutConfig",
    "Layout",
    "LayoutSpec",
    "UniformLayoutConfig",
    "add_layout_dir",
    "concatenate",
    "draw_layout",
    "layout_config",
    "layout_dirs",
    "layout_kinds",
    "layout_spec",
    "poi_extent",
    "register_layout",
    "require",
    "validate_layout_config",
]

ROVER_STARTS = ("uniform", "perimeter")


@dataclass
class UniformLayoutConfig:
    """POIs placed uniformly at random; rovers at random too, or spread on the world's edge.

    ``radius_range`` and ``value_range`` are ``[low, high]``; equal bounds give a constant.
    ``margin`` keeps POIs that far from the world's edges. ``rover_start``: ``uniform`` (anywhere,
    the paper) or ``perimeter`` (evenly spaced along the world's edge from a random offset, so
    that no two rovers start together and untrained rovers rarely meet at a POI).
    """

    kind: str = "uniform"
    n_pois: int = 18  # at most MAX_POIS
    coupling: int = 3
    radius_range: list[float] = field(default_factory=lambda: [2.0, 5.0])
    value_range: list[float] = field(default_factory=lambda: [1.0, 1.0])
    margin: float = 0.0
    rover_start: str = "uniform"


@dataclass
class ConcentricLayoutConfig:
    """Two rings of POIs around the world's centre; rovers start at the centre.

    ``n_inner + n_outer`` is at most :data:`MAX_POIS`.
    POIs are evenly spaced on each ring; the outer ring is rotated by half a spacing so that no
    outer POI hides directly behind an inner one. Rovers start evenly spaced on a circle of radius
    ``start_spread`` around the centre (0 puts them all on the centre point).
    """

    kind: str = "concentric"
    n_inner: int = 6
    n_outer: int = 6
    inner_ring_radius: float = 6.0
    outer_ring_radius: float = 13.0
    inner_value: float = 5.0
    outer_value: float = 15.0
    inner_coupling: int = 3
    outer_coupling: int = 3
    obs_radius: float = 3.0
    start_spread: float = 1.0


def _validate_uniform(
    cfg: UniformLayoutConfig, *, n_rovers: int, world: tuple[float, float]
) -> None:
    width, height = world
    require(
        1 <= cfg.n_pois <= MAX_POIS,
        "layout.n_pois",
        f"in [1, {MAX_POIS}] (MAX_POIS)",
        cfg.n_pois,
    )
    require(cfg.coupling >= 1, "layout.coupling", ">= 1", cfg.coupling)
    _range(cfg.radius_range, "layout.radius_range", positive=True)
    _range(cfg.value_range, "layout.value_range", positive=False)
    require(
        0 <= cfg.margin < min(width, height) / 2,
        "layout.margin",
        f"in [0, {min(width, height) / 2:g})",
        cfg.margin,
    )
    require(
        cfg.rover_start in ROVER_STARTS,
        "layout.rover_start",
        f"one of {ROVER_STARTS}",
        cfg.rover_start,
    )


def _validate_concentric(
    cfg: ConcentricLayoutConfig, *, n_rovers: int, world: tuple[float, float]
) -> None:
    width, height = world
    require(cfg.n_inner >= 0, "layout.n_inner", ">= 0", cfg.n_inner)
    require(cfg.n_outer >= 0, "layout.n_outer", ">= 0", cfg.n_outer)
    require(
        1 <= cfg.n_inner + cfg.n_outer <= MAX_POIS,
        "layout.n_inner + layout.n_outer",
        f"in [1, {MAX_POIS}] (MAX_POIS)",
        cfg.n_inner + cfg.n_outer,
    )
    half = min(width, height) / 2
    require(
        0 < cfg.inner_ring_radius <= half,
        "layout.inner_ring_radius",
        f"in (0, {half:g}]",
        cfg.inner_ring_radius,
    )
    require(
        cfg.inner_ring_radius < cfg.outer_ring_radius <= half,
        "layout.outer_ring_radius",
        f"in (inner_ring_radius={cfg.inner_ring_radius:g}, {half:g}]",
        cfg.outer_ring_radius,
    )
    require(cfg.inner_value >= 0, "layout.inner_value", ">= 0", cfg.inner_value)
    require(cfg.outer_value >= 0, "layout.outer_value", ">= 0", cfg.outer_value)
    require(cfg.inner_coupling >= 1, "layout.inner_coupling", ">= 1", cfg.inner_coupling)
    require(cfg.outer_coupling >= 1, "layout.outer_coupling", ">= 1", cfg.outer_coupling)
    require(cfg.obs_radius > 0, "layout.obs_radius", "> 0", cfg.obs_radius)
    require(
        0 <= cfg.start_spread < cfg.inner_ring_radius,
        "layout.start_spread",
        f"in [0, inner_ring_radius={cfg.inner_ring_radius:g})",
        cfg.start_spread,
    )


def _uniform_extent(cfg: UniformLayoutConfig, **_: Any) -> tuple[int, float]:
    """``n_pois`` times the top of ``value_range``."""
    return cfg.n_pois, cfg.n_pois * float(cfg.value_range[1])


def _concentric_extent(cfg: ConcentricLayoutConfig, **_: Any) -> tuple[int, float]:
    """Both rings' values."""
    total = cfg.n_inner * cfg.inner_value + cfg.n_outer * cfg.outer_value
    return cfg.n_inner + cfg.n_outer, total


def _uniform(cfg: UniformLayoutConfig, draws: int, n_rovers: int, world, gen) -> Layout:
    width, height = world
    lo = torch.tensor([cfg.margin, cfg.margin], dtype=torch.float64, device="cpu")
    span = torch.tensor(
        [width - 2 * cfg.margin, height - 2 * cfg.margin], dtype=torch.float64, device="cpu"
    )
    pois = lo + span * torch.rand(
        draws, cfg.n_pois, 2, generator=gen, dtype=torch.float64, device="cpu"
    )
    radius = _in_range(cfg.radius_range, (draws, cfg.n_pois), gen)
    values = _in_range(cfg.value_range, (draws, cfg.n_pois), gen)
    if cfg.rover_start == "perimeter":
        start = _perimeter(draws, n_rovers, world, gen)
    else:
        wh = torch.tensor([width, height], dtype=torch.float64, device="cpu")
        start = wh * torch.rand(
            draws, n_rovers, 2, generator=gen, dtype=torch.float64, device="cpu"
        )
    coupling = torch.full((draws, cfg.n_pois), cfg.coupling, dtype=torch.long, device="cpu")
    return Layout(pois, values, radius, coupling, start)


def _perimeter(draws: int, n_rovers: int, world, gen) -> Tensor:
    """``[draws, N, 2]`` points evenly spaced along the rectangle's edge, from a random offset."""
    width, height = world
    length = 2 * (width + height)
    offset = torch.rand(draws, 1, generator=gen, dtype=torch.float64, device="cpu") * length
    steps = torch.arange(n_rovers, dtype=torch.float64, device="cpu") * (length / n_rovers)
    s = (offset + steps) % length  # arc length along the edge: bottom, right, top, left
    x = torch.where(
        s < width,
        s,
        torch.where(
            s < width + height,
            width,
            torch.where(s < 2 * width + height, 2 * width + height - s, 0.0),
        ),
    )
    y = torch.where(
        s < width,
        0.0,
        torch.where(
            s < width + height, s - width, torch.where(s < 2 * width + height, height, length - s)
        ),
    )
    return torch.stack([x, y], dim=-1)


def _concentric(cfg: ConcentricLayoutConfig, draws: int, n_rovers: int, world, gen) -> Layout:
    centre = torch.tensor([world[0] / 2, world[1] / 2], dtype=torch.float64, device="cpu")

    def ring(count: int, radius: float, phase: float) -> Tensor:
        angle = phase + 2 * math.pi * torch.arange(count, dtype=torch.float64, device="cpu") / max(
            count, 1
        )
        return centre + radius * torch.stack([torch.cos(angle), torch.sin(angle)], dim=-1)

    outer_phase = math.pi / max(cfg.n_outer, 1) if cfg.n_outer else 0.0
    pois = torch.cat(
        [
            ring(cfg.n_inner, cfg.inner_ring_radius, 0.0),
            ring(cfg.n_outer, cfg.outer_ring_radius, outer_phase),
        ]
    )
    values = torch.cat(
        [
            torch.full((cfg.n_inner,), cfg.inner_value, dtype=torch.float64, device="cpu"),
            torch.full((cfg.n_outer,), cfg.outer_value, dtype=torch.float64, device="cpu"),
        ]
    )
    coupling = torch.cat(
        [
            torch.full((cfg.n_inner,), cfg.inner_coupling, dtype=torch.long, device="cpu"),
            torch.full((cfg.n_outer,), cfg.outer_coupling, dtype=torch.long, device="cpu"),
        ]
    )
    radius = torch.full((pois.shape[0],), cfg.obs_radius, dtype=torch.float64, device="cpu")
    start = ring(n_rovers, cfg.start_spread, 0.0)
    return Layout(
        *(t.unsqueeze(0).expand(draws, *t.shape) for t in (pois, values, radius, coupling, start))
    )


def _in_range(bounds, shape, gen) -> Tensor:
    lo, hi = float(bounds[0]), float(bounds[1])
    return lo + (hi - lo) * torch.rand(*shape, generator=gen, dtype=torch.float64, device="cpu")


def _range(bounds, name: str, *, positive: bool) -> None:
    ok = isinstance(bounds, (list, tuple)) and len(bounds) == 2
    require(ok, name, "a [low, high] pair", bounds)
    lo, hi = float(bounds[0]), float(bounds[1])
    if positive:
        require(lo > 0, name, "[low, high] with 0 < low <= high", bounds)
    else:
        require(lo >= 0, name, "[low, high] with 0 <= low <= high", bounds)
    require(lo <= hi, name, "[low, high] with low <= high", bounds)


register_layout(
    "uniform",
    config=UniformLayoutConfig,
    draw=_uniform,
    validate=_validate_uniform,
    extent=_uniform_extent,
)
register_layout(
    "concentric",
    config=ConcentricLayoutConfig,
    draw=_concentric,
    validate=_validate_concentric,
    extent=_concentric_extent,
)
