"""The layout registry: a drawn :class:`Layout`, and how a layout kind is registered and drawn.

A layout kind is a config dataclass (with a ``kind`` field defaulting to its name) and a
function that draws it, registered with :func:`register_layout`; the shipped kinds
(``uniform``, ``concentric``: :mod:`egr_gp.domain.layouts`; ``file``:
:mod:`egr_gp.domain.layout_files`) register themselves there, a user's layout from the user's
module. :func:`draw_layout`, :func:`validate_layout_config` and :func:`poi_extent` look the kind
up here and never compare kind names. The training layer stores each registered config as the
Hydra option ``env/layout=<kind>``.

Example::

    @dataclass
    class LineLayoutConfig:
        kind: str = "line"
        n_pois: int = 5

    def draw_line(cfg, draws, n_rovers, world, generator) -> Layout:
        ...  # CPU tensors with a leading dimension of `draws`

    register_layout("line", config=LineLayoutConfig, draw=draw_line)

Shapes: B worlds (draws), N rovers, P POIs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import torch
from torch import Tensor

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


Draw = Callable[[Any, int, int, tuple[float, float], torch.Generator], Layout]


class LayoutSpec(NamedTuple):
    """A registered layout kind.

    Attributes:
        kind: its name (``env.layout.kind``, ``env/layout=<kind>``).
        config: its config dataclass.
        draw: ``draw(cfg, draws, n_rovers, world, generator) -> Layout`` of ``draws`` worlds,
            tensors on the CPU (positions, values and radii float64, coupling long), drawn
            from ``generator`` only (same generator state, same layout).
        validate: ``validate(cfg, n_rovers=, world=)`` raises a ValueError naming the first
            out-of-range ``layout.<field>`` (:func:`require` helps).
        extent: ``extent(cfg, n_rovers=, world=) -> (P, V)``: the POIs of a draw and the
            largest sum of their values a draw can hold (the config checks bound sensor
            readings with it); None: one draw's.
    """

    kind: str
    config: type
    draw: Draw
    validate: Callable[..., None]
    extent: Callable[..., tuple[int, float]] | None = None


LAYOUTS: dict[str, LayoutSpec] = {}


def _no_checks(cfg: Any, *, n_rovers: int, world: tuple[float, float]) -> None:
    """The default ``validate``: OmegaConf checks the types."""


def register_layout(
    kind: str,
    *,
    config: type,
    draw: Draw,
    validate: Callable[..., None] | None = None,
    extent: Callable[..., tuple[int, float]] | None = None,
    replace: bool = False,
) -> LayoutSpec:
    """Register a layout kind (the fields of :class:`LayoutSpec`); ``config`` is a dataclass
    whose ``kind`` field defaults to ``kind`` and whose every field has a default.
    ``replace``: replace an earlier registration of ``kind``. Returns the spec."""
    if not isinstance(kind, str) or not kind.isidentifier():
        raise ValueError(f"a layout kind must be a name such as 'line', got {kind!r}")
    if not (isinstance(config, type) and dataclasses.is_dataclass(config)):
        raise TypeError(f"config of layout {kind!r} must be a dataclass, got {config!r}")
    defaults = {f.name: f.default for f in dataclasses.fields(config)}
    if defaults.get("kind") != kind:
        raise ValueError(
            f"config {config.__name__} of layout {kind!r} needs a field `kind: str = {kind!r}`, "
            f"got {defaults.get('kind', 'none')!r}"
        )
    if not callable(draw):
        raise TypeError(f"draw of layout {kind!r} must be callable, got {draw!r}")
    if kind in LAYOUTS and not replace:
        raise ValueError(f"layout kind {kind!r} is already registered; pass replace=True")
    spec = LayoutSpec(kind, config, draw, validate or _no_checks, extent)
    LAYOUTS[kind] = spec
    return spec


def layout_kinds() -> tuple[str, ...]:
    """Every registered layout kind."""
    return tuple(LAYOUTS)


def layout_spec(kind: str) -> LayoutSpec:
    """The registered kind ``kind``, or a ValueError naming ``layout.kind``."""
    if kind not in LAYOUTS:
        raise ValueError(f"layout.kind must be one of {layout_kinds()}, got {kind!r}")
    return LAYOUTS[kind]


def layout_config(cfg: Any) -> Any:
    """A layout config dataclass as it is (checked against its kind), or a plain mapping with
    a ``kind`` key (default ``uniform``) turned into its kind's dataclass."""
    configs = {spec.config: kind for kind, spec in LAYOUTS.items()}
    if type(cfg) in configs:
        expected = configs[type(cfg)]
        if cfg.kind != expected:
            raise ValueError(
                f"layout.kind is {cfg.kind!r} but the layout config is a {type(cfg).__name__} "
                f"(kind {expected!r}); give the {cfg.kind} layout's own config or a mapping"
            )
        return cfg
    if not isinstance(cfg, Mapping) or type(cfg).__name__ == "DictConfig":
        raise TypeError(
            f"a layout config must be a registered layout dataclass or a plain mapping, got "
            f"{type(cfg).__name__} (an OmegaConf node: OmegaConf.to_object(node) first)"
        )
    data = dict(cfg)
    kind = data.get("kind", "uniform")
    spec = layout_spec(kind)
    try:
        return spec.config(**data)
    except TypeError as e:
        raise ValueError(f"layout ({kind}): {e}") from None


def validate_layout_config(cfg: Any, *, n_rovers: int, world: tuple[float, float]) -> None:
    """Raise a ValueError naming the first field that is out of range."""
    layout_spec(cfg.kind).validate(cfg, n_rovers=n_rovers, world=world)


def poi_extent(cfg: Any, *, n_rovers: int, world: tuple[float, float]) -> tuple[int, float]:
    """``(P, V)``: the number of POIs of a draw of the layout ``cfg`` and the largest sum of
    their values it can hold (its kind's ``extent``, or one draw's count and sum)."""
    cfg = layout_config(cfg)
    spec = layout_spec(cfg.kind)
    if spec.extent is not None:
        return spec.extent(cfg, n_rovers=n_rovers, world=world)
    lay = spec.draw(cfg, 1, n_rovers, world, torch.Generator(device="cpu"))
    return lay.n_pois, float(lay.values.sum())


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
    lay = layout_spec(cfg.kind).draw(cfg, draws, n_rovers, world, generator)
    _check_drawn(cfg.kind, lay, draws, n_rovers)
    return Layout(
        *(
            t.expand(batch_size, *t.shape[1:]).to(
                device=device, dtype=t.dtype if t.dtype == torch.long else dtype
            )
            for t in (lay.pois, lay.values, lay.radius, lay.coupling, lay.rover_start)
        ),
        max_coupling=int(lay.coupling.max()) if lay.coupling.numel() else 0,
    )


def _check_drawn(kind: str, lay: Layout, draws: int, n_rovers: int) -> None:
    """A draw's shapes and sizes, so that a layout kind's mistake is named where it is made."""
    if not isinstance(lay, Layout):
        raise TypeError(f"layout {kind!r}: draw must return a Layout, got {type(lay).__name__}")
    p = lay.pois.shape[-2] if lay.pois.ndim == 3 else -1
    want = {
        "pois": (draws, p, 2),
        "values": (draws, p),
        "radius": (draws, p),
        "coupling": (draws, p),
        "rover_start": (draws, n_rovers, 2),
    }
    for name, shape in want.items():
        got = tuple(getattr(lay, name).shape)
        if got != shape:
            raise ValueError(
                f"layout {kind!r}: draw returned {name} of shape {got}, expected {shape} "
                f"([draws, P, ...] with draws={draws}, N={n_rovers})"
            )
    require(1 <= p <= MAX_POIS, f"layout ({kind}) POI count", f"in [1, {MAX_POIS}]", p)
    if lay.coupling.dtype != torch.long:
        raise ValueError(
            f"layout {kind!r}: coupling must be a long tensor, got {lay.coupling.dtype}"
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


def require(ok: bool, name: str, expected: str, got: Any) -> None:
    """Raise a ValueError naming the field unless ``ok`` (shared by the layout checks)."""
    if not ok:
        raise ValueError(f"{name} must be {expected}, got {got!r}")
