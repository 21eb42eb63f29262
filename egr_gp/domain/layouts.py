"""World layouts: where the POIs are, what they are worth, and where the rovers start.

Three kinds, each a config dataclass (usable as a Hydra structured config) and one function that
draws a :class:`Layout` from it:

* ``uniform``: POIs and rover starts placed uniformly at random (the paper's first experiment);
  radius and value drawn per POI from ranges (equal bounds give a constant).
* ``concentric``: an inner and an outer ring of POIs with their own value and coupling, rovers
  starting at the centre (the paper's second experiment).
* ``file``: a YAML or JSON file listing the POIs (and optionally the rover starts).

Drawing is deterministic given the ``torch.Generator``: same seed, same world. With
``shared=True`` one layout is drawn and broadcast to all B worlds (B rollouts of the same task,
what REINFORCE needs); with ``shared=False`` each world gets its own draw.

Shapes: B worlds, N rovers, P POIs.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import yaml
from torch import Tensor

LAYOUT_KINDS = ("uniform", "concentric", "file")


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
    """POIs and rovers placed uniformly at random.

    ``radius_range`` and ``value_range`` are ``[low, high]``; equal bounds give a constant.
    ``margin`` keeps POIs that far from the world's edges.
    """

    kind: str = "uniform"
    n_pois: int = 18
    coupling: int = 3
    radius_range: list[float] = field(default_factory=lambda: [2.0, 5.0])
    value_range: list[float] = field(default_factory=lambda: [1.0, 1.0])
    margin: float = 0.0


@dataclass
class ConcentricLayoutConfig:
    """Two rings of POIs around the world's centre; rovers start at the centre.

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
    which must then agree with the environment's world.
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
        lay = _from_file(cfg, draws, n_rovers, world, generator)
    return Layout(
        *(
            t.expand(batch_size, *t.shape[1:]).to(
                device=device, dtype=t.dtype if t.dtype == torch.long else dtype
            )
            for t in (lay.pois, lay.values, lay.radius, lay.coupling, lay.rover_start)
        ),
        max_coupling=int(lay.coupling.max()) if lay.coupling.numel() else 0,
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
        _require(cfg.n_pois >= 1, "layout.n_pois", ">= 1", cfg.n_pois)
        _require(cfg.coupling >= 1, "layout.coupling", ">= 1", cfg.coupling)
        _range(cfg.radius_range, "layout.radius_range", positive=True)
        _range(cfg.value_range, "layout.value_range", positive=False)
        _require(
            0 <= cfg.margin < min(width, height) / 2,
            "layout.margin",
            f"in [0, {min(width, height) / 2:g})",
            cfg.margin,
        )
    elif cfg.kind == "concentric":
        _require(cfg.n_inner >= 0, "layout.n_inner", ">= 0", cfg.n_inner)
        _require(cfg.n_outer >= 0, "layout.n_outer", ">= 0", cfg.n_outer)
        _require(
            cfg.n_inner + cfg.n_outer >= 1,
            "layout.n_inner + layout.n_outer",
            ">= 1",
            cfg.n_inner + cfg.n_outer,
        )
        half = min(width, height) / 2
        _require(
            0 < cfg.inner_ring_radius <= half,
            "layout.inner_ring_radius",
            f"in (0, {half:g}]",
            cfg.inner_ring_radius,
        )
        _require(
            cfg.inner_ring_radius < cfg.outer_ring_radius <= half,
            "layout.outer_ring_radius",
            f"in (inner_ring_radius={cfg.inner_ring_radius:g}, {half:g}]",
            cfg.outer_ring_radius,
        )
        _require(cfg.inner_value >= 0, "layout.inner_value", ">= 0", cfg.inner_value)
        _require(cfg.outer_value >= 0, "layout.outer_value", ">= 0", cfg.outer_value)
        _require(cfg.inner_coupling >= 1, "layout.inner_coupling", ">= 1", cfg.inner_coupling)
        _require(cfg.outer_coupling >= 1, "layout.outer_coupling", ">= 1", cfg.outer_coupling)
        _require(cfg.obs_radius > 0, "layout.obs_radius", "> 0", cfg.obs_radius)
        _require(
            0 <= cfg.start_spread < cfg.inner_ring_radius,
            "layout.start_spread",
            f"in [0, inner_ring_radius={cfg.inner_ring_radius:g})",
            cfg.start_spread,
        )
    elif cfg.kind == "file":
        _require(bool(cfg.path), "layout.path", "a path to a YAML or JSON layout file", cfg.path)
        _require(cfg.default_value >= 0, "layout.default_value", ">= 0", cfg.default_value)
        _require(cfg.default_radius > 0, "layout.default_radius", "> 0", cfg.default_radius)
        _require(cfg.default_coupling >= 1, "layout.default_coupling", ">= 1", cfg.default_coupling)
    else:
        raise ValueError(f"layout.kind must be one of {LAYOUT_KINDS}, got {cfg.kind!r}")


def load_layout_file(path: str | Path) -> dict[str, Any]:
    """Read a layout file (``.yaml``/``.yml`` or ``.json``) into a dict, with clear errors."""
    path = Path(path)
    if not path.is_file() and not path.is_absolute():
        # the shipped layouts (conf/layout_files, packaged as egr_gp.conf) work from any directory
        import importlib.resources

        shipped = Path(str(importlib.resources.files("egr_gp.conf").joinpath(str(path))))
        path = shipped if shipped.is_file() else path
    if not path.is_file():
        raise ValueError(f"layout.path: no such file: {path}")
    text = path.read_text()
    try:
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as e:
        raise ValueError(
            f"layout.path: {path} is not valid {path.suffix[1:].upper()}: {e}"
        ) from None
    if not isinstance(data, dict) or "pois" not in data:
        raise ValueError(f"layout.path: {path} must be a mapping with a 'pois' list")
    return data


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
    wh = torch.tensor([width, height], dtype=torch.float64, device="cpu")
    start = wh * torch.rand(draws, n_rovers, 2, generator=gen, dtype=torch.float64, device="cpu")
    coupling = torch.full((draws, cfg.n_pois), cfg.coupling, dtype=torch.long, device="cpu")
    return Layout(pois, values, radius, coupling, start)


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


def _from_file(cfg: FileLayoutConfig, draws: int, n_rovers: int, world, gen) -> Layout:
    data = load_layout_file(cfg.path)
    width, height = world
    if "world" in data:
        w = data["world"]
        ok = isinstance(w, (list, tuple)) and len(w) == 2
        if ok:
            ok = [_number(v, f"layout file {cfg.path}: world") for v in w] == [width, height]
        if not ok:
            raise ValueError(
                f"layout file {cfg.path}: world {w} does not match the environment's world "
                f"[{width:g}, {height:g}]"
            )
    rows = data["pois"]
    if not isinstance(rows, list) or not rows:
        raise ValueError(f"layout file {cfg.path}: 'pois' must be a non-empty list")
    pois, values, radius, coupling = [], [], [], []
    for i, row in enumerate(rows):
        where = f"layout file {cfg.path}: pois[{i}]"
        if not isinstance(row, dict) or "x" not in row or "y" not in row:
            raise ValueError(f"{where} must be a mapping with at least x and y")
        x, y = _number(row["x"], f"{where}.x"), _number(row["y"], f"{where}.y")
        _require(
            0 <= x <= width and 0 <= y <= height,
            f"{where}.x/y",
            f"inside the world [0, {width:g}] x [0, {height:g}]",
            (x, y),
        )
        v = _number(row.get("value", cfg.default_value), f"{where}.value")
        r = _number(row.get("radius", cfg.default_radius), f"{where}.radius")
        c = row.get("coupling", cfg.default_coupling)
        _require(v >= 0, f"{where}.value", ">= 0", v)
        _require(r > 0, f"{where}.radius", "> 0", r)
        _require(
            isinstance(c, int) and not isinstance(c, bool) and c >= 1,
            f"{where}.coupling",
            "an integer >= 1",
            c,
        )
        pois.append((x, y))
        values.append(v)
        radius.append(r)
        coupling.append(c)
    pois_t = torch.tensor(pois, dtype=torch.float64, device="cpu").expand(draws, -1, -1)
    per = [
        torch.tensor(a, dtype=torch.float64, device="cpu").expand(draws, -1)
        for a in (values, radius)
    ]
    coupling_t = torch.tensor(coupling, dtype=torch.long, device="cpu").expand(draws, -1)
    if data.get("rovers") is not None:
        rovers = data["rovers"]
        if not isinstance(rovers, list) or len(rovers) != n_rovers:
            raise ValueError(
                f"layout file {cfg.path}: 'rovers' must list one start position per rover "
                f"(n_rovers={n_rovers}), got "
                f"{len(rovers) if isinstance(rovers, list) else repr(rovers)}"
            )
        starts = []
        for j, p in enumerate(rovers):
            where = f"layout file {cfg.path}: rovers[{j}]"
            _require(isinstance(p, (list, tuple)) and len(p) == 2, where, "an [x, y] pair", p)
            starts.append([_number(p[0], f"{where}.x"), _number(p[1], f"{where}.y")])
        start = torch.tensor(starts, dtype=torch.float64, device="cpu")
        if bool(
            (
                (start < 0)
                | (start > torch.tensor([width, height], dtype=torch.float64, device="cpu"))
            ).any()
        ):
            raise ValueError(f"layout file {cfg.path}: every rover start must lie inside the world")
        start = start.expand(draws, -1, -1)
    else:
        wh = torch.tensor([width, height], dtype=torch.float64, device="cpu")
        start = wh * torch.rand(
            draws, n_rovers, 2, generator=gen, dtype=torch.float64, device="cpu"
        )
    return Layout(pois_t, per[0], per[1], coupling_t, start)


def _in_range(bounds, shape, gen) -> Tensor:
    lo, hi = float(bounds[0]), float(bounds[1])
    return lo + (hi - lo) * torch.rand(*shape, generator=gen, dtype=torch.float64, device="cpu")


def _range(bounds, name: str, *, positive: bool) -> None:
    ok = isinstance(bounds, (list, tuple)) and len(bounds) == 2
    _require(ok, name, "a [low, high] pair", bounds)
    lo, hi = float(bounds[0]), float(bounds[1])
    if positive:
        _require(lo > 0, name, "[low, high] with 0 < low <= high", bounds)
    else:
        _require(lo >= 0, name, "[low, high] with 0 <= low <= high", bounds)
    _require(lo <= hi, name, "[low, high] with low <= high", bounds)


def _number(x: Any, name: str) -> float:
    """A finite number from a layout file, or a ValueError naming the file and field."""
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise ValueError(f"{name} must be a finite number, got {x!r}")
    return float(x)


def _require(ok: bool, name: str, expected: str, got: Any) -> None:
    if not ok:
        raise ValueError(f"{name} must be {expected}, got {got!r}")
