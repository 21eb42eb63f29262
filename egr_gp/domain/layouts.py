"""World layouts: where the POIs are, what they are worth, and where the rovers start.

Three kinds, each a config dataclass (usable as a Hydra structured config) and one function that
draws a :class:`Layout` from it:

* ``uniform``: POIs and rover starts placed uniformly at random (the paper's first experiment);
  radius and value drawn per POI from ranges (equal bounds give a constant).
* ``concentric``: an inner and an outer ring of POIs with their own value and coupling, rovers
  starting at the centre (the paper's second experiment).
* ``file``: a YAML or JSON file listing the POIs (and optionally the rover starts).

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

LAYOUT_KINDS = ("uniform", "concentric", "file")
ROVER_STARTS = ("uniform", "perimeter")
# The most POIs one layout may hold. Every step computes each rover's distance to every POI of
# every world (``[B, N, P + N]`` work tensors) and the counterfactuals score every POI again per
# rover and partner count, so the cost grows with P: 10,000 POIs take about 60 ms a step at the
# default B = 32, N = 10 on one core (0.3 ms for the paper's 18); 200,000 stalled a run.
MAX_POIS = 10_000


@dataclass
class Layout:
    """A drawn layout, batch first.

    Attributes:
        pois: ``[B, P, 2]`` POI positions.
        values: ``[B, P]`` POI values.
        radius: ``[B, P]`` observation radii.
        coupling: ``[B, P]`` long, rovers needed at once.
        rover_start: ``[B, N, 2]`` start positions.
        max_coupling: the largest coupling, kept on the host (None: unknown), so that the hot
            paths need not read it from the device.
    """

    pois: Tensor
    values: Tensor
    radius: Tensor
    coupling: Tensor
    rover_start: Tensor
    max_coupling: int | None = None

    @property
    def n_pois(self) -> int:
        return self.pois.shape[-2]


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


@dataclass
class FileLayoutConfig:
    """A layout read from a YAML or JSON file.

    The file holds ``pois``: a list of ``{x, y, value, radius, coupling}`` (value, radius and
    coupling fall back to the defaults below), and optionally ``rovers``: a list of ``[x, y]``
    start positions (one per rover; random starts when absent) and ``world: [width, height]``,
    which must then agree with the environment's world. At most :data:`MAX_POIS` POIs; no key
    twice in one mapping; numbers within the float32 range the environment computes in.
    """

    kind: str = "file"
    path: str = ""
    default_value: float = 1.0
    default_radius: float = 3.0
    default_coupling: int = 3


def draw_layout(
    cfg: Any,
    *,
    batch_size: int,
    n_rovers: int,
    world: tuple[float, float],
    generator: torch.Generator,
    shared: bool = True,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> Layout:
    """Draw a layout for ``batch_size`` worlds.

    Args:
        cfg: a layout config dataclass, or a mapping with a ``kind`` key and the same fields.
        batch_size: B.
        n_rovers: N.
        world: ``(width, height)``.
        generator: the random source (CPU generator).
        shared: one draw broadcast to all worlds (True) or one draw per world (False).

    Returns:
        A :class:`Layout` with tensors on ``device`` in ``dtype``.
    """
    cfg = layout_config(cfg)
    validate_layout_config(cfg, n_rovers=n_rovers, world=world)
    draws = 1 if shared else batch_size
    if cfg.kind == "uniform":
        lay = _uniform(cfg, draws, n_rovers, world, generator)
    elif cfg.kind == "concentric":
        lay = _concentric(cfg, draws, n_rovers, world)
    else:
        from egr_gp.domain.layout_files import layout_from_file

        lay = layout_from_file(cfg, draws, n_rovers, world, generator)
    return Layout(
        *(
            t.expand(batch_size, *t.shape[1:]).to(
                device=device, dtype=t.dtype if t.dtype == torch.long else dtype
            )
            for t in (lay.pois, lay.values, lay.radius, lay.coupling, lay.rover_start)
        ),
        max_coupling=int(lay.coupling.max()) if lay.coupling.numel() else 0,
    )


def concatenate(layouts: list[Layout]) -> Layout:
    """Layouts of ``B_1, .., B_G`` worlds (the same P and N) as one of ``sum B_g`` worlds."""
    known = [lay.max_coupling for lay in layouts]
    return Layout(
        *(
            torch.cat([getattr(lay, name) for lay in layouts])
            for name in ("pois", "values", "radius", "coupling", "rover_start")
        ),
        max_coupling=None if None in known else max(known),
    )


def layout_config(cfg: Any) -> UniformLayoutConfig | ConcentricLayoutConfig | FileLayoutConfig:
    """Turn a mapping (or OmegaConf node) with a ``kind`` key into its config dataclass."""
    if isinstance(cfg, (UniformLayoutConfig, ConcentricLayoutConfig, FileLayoutConfig)):
        expected = type(cfg)().kind
        if cfg.kind != expected:
            raise ValueError(
                f"layout.kind is {cfg.kind!r} but the layout config is a {type(cfg).__name__} "
                f"(kind {expected!r}); give the {cfg.kind} layout's own config or a mapping"
            )
        return cfg
    if type(cfg).__name__ == "DictConfig":  # an OmegaConf node, e.g. from Hydra
        from omegaconf import OmegaConf

        data = OmegaConf.to_container(cfg, resolve=True)
    else:
        data = dict(cfg)
    kind = data.get("kind", "uniform")
    classes = {
        "uniform": UniformLayoutConfig,
        "concentric": ConcentricLayoutConfig,
        "file": FileLayoutConfig,
    }
    if kind not in classes:
        raise ValueError(f"layout.kind must be one of {LAYOUT_KINDS}, got {kind!r}")
    try:
        return classes[kind](**data)
    except TypeError as e:
        raise ValueError(f"layout ({kind}): {e}") from None


def validate_layout_config(cfg: Any, *, n_rovers: int, world: tuple[float, float]) -> None:
    """Raise a ValueError naming the first field that is out of range."""
    width, height = world
    if cfg.kind == "uniform":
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
    elif cfg.kind == "concentric":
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
    elif cfg.kind == "file":
        require(bool(cfg.path), "layout.path", "a path to a YAML or JSON layout file", cfg.path)
        require(cfg.default_value >= 0, "layout.default_value", ">= 0", cfg.default_value)
        require(cfg.default_radius > 0, "layout.default_radius", "> 0", cfg.default_radius)
        require(cfg.default_coupling >= 1, "layout.default_coupling", ">= 1", cfg.default_coupling)
    else:
        raise ValueError(f"layout.kind must be one of {LAYOUT_KINDS}, got {cfg.kind!r}")


def poi_extent(cfg: Any, *, n_rovers: int, world: tuple[float, float]) -> tuple[int, float]:
    """``(P, V)``: the number of POIs of a draw of the layout ``cfg`` and the largest sum of
    their values it can hold: ``n_pois`` times the top of ``value_range`` (uniform), both rings'
    values (concentric), the file's (file: the file is read and checked here)."""
    cfg = layout_config(cfg)
    if cfg.kind == "uniform":
        return cfg.n_pois, cfg.n_pois * float(cfg.value_range[1])
    if cfg.kind == "concentric":
        total = cfg.n_inner * cfg.inner_value + cfg.n_outer * cfg.outer_value
        return cfg.n_inner + cfg.n_outer, total
    from egr_gp.domain.layout_files import layout_from_file

    lay = layout_from_file(cfg, 1, n_rovers, world, torch.Generator(device="cpu"))
    return lay.n_pois, float(lay.values.sum())


# ---------------------------------------------------------------------------------------------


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


def _concentric(cfg: ConcentricLayoutConfig, draws: int, n_rovers: int, world) -> Layout:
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


def require(ok: bool, name: str, expected: str, got: Any) -> None:
    """Raise a ValueError naming the field unless ``ok`` (shared by the layout checks)."""
    if not ok:
        raise ValueError(f"{name} must be {expected}, got {got!r}")
