"""Feature maps: what a reward model sees, and how the counterfactuals of eqs. 11-12 enter it.

The paper does not say which input a GP reward model takes, nor how removing the agent
(``z_{-i}``) or adding ``n`` partners (``z_{+n}``) is expressed in it. Each map is a
:class:`FeatureMap` class, registered by its ``kind`` in :data:`FEATURE_MAPS`
(:func:`register_feature_map`, also for a map of the user's own); every shipped feature is
scaled into [0, 1] with fixed bounds (so kernels and inducing points live in the unit cube):

* ``position_count`` (default, D = 3): ``[x / W, y / H, k / k_max]`` with ``k`` the number of
  rovers within ``count_radius`` of the agent, the agent included. ``z_{-i}``: ``k - 1`` at the
  same position (the agent's neighbourhood without it); ``z_{+n}``: ``k + n`` (the partners stand
  where the agent stands and count toward coupling, as in the spec). ``k_max = N + n_max``.
  ``count_cap`` > 0 bounds the count: ``min(k, cap) / cap``, so that ``z_{+n}`` never leaves the
  counts the data can reach (with the cap at the coupling, every count that can change an
  observation is represented and the ones beyond, which cannot, fold onto it).
* ``sensors`` (D = 8): the 8 sensor values, squashed by ``v / (1 + v)``. Rover channels count the
  agent itself as a rover at distance ``min_dist`` spread equally over the 4 quadrants; ``z_{-i}``
  drops that self term, ``z_{+n}`` adds ``n`` more such terms (partners at the agent's position).
* ``poi_relative`` (D = 3), under which ``z_{-i}`` and ``z_{+n}`` cross the coupling threshold:
  for each rover its nearest POI ``p`` in units of the POIs' radii (``argmin_p d / r_p``), then
  ``[min(d / r_p, distance_cap) / distance_cap, min(k / c_p, coupling_cap) / coupling_cap,
  inside]`` with ``k`` the rovers strictly inside ``p``'s radius, the rover itself included when
  it is inside (``inside`` = 1, its own flag), and ``c_p`` the coupling. The raw ratio ``k / c_p``
  is 1 exactly when the coupling is met, and the others' count is ``k - inside``. ``z_{-i}``: the
  rover is removed, so its distance and flag stay (they say where it is) and its contribution to
  the count goes: ``k - inside``; ``z_{+n}``: ``k + n * inside`` (partners at its place count
  only where it is inside). It reads the layout (POI positions, radii, couplings: ``layout=``).

* ``poi_occupancy`` (D = 4): ``poi_relative`` and ``1{k >= c_p}``, whether the nearest POI's
  coupling is met (a step the kernel sees as such).

Team states (:meth:`FeatureMap.team_states`, for a model over the joint state such as
:class:`~egr_gp.models.team.TeamGPRewardModel`): every rover's local state in ``z``, in each
``z_{-i}`` (rover ``i``'s term dropped, every other rover's count recomputed without it) and in
each ``z_{+n}`` (``n`` copies at rover ``i``'s place, which share its state, and every count that
sees that place raised by ``n``). The count maps (``position_count``, ``poi_relative``) give them
from one membership matrix ``member[j, l]`` (rover ``l`` counts in rover ``j``'s count):
``k_j(z_{-i}) = k_j - member[j, i]``, ``k_j(z_{+n}) = k_j + n member[j, i]``. ``sensors`` has
none (the others' sensor readings are not recomputed).

Shapes: ``...`` batch dimensions (B worlds or world-steps), N = A rovers, K partners
(n = 1 .. K), P POIs, D features.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import torch
from torch import Tensor

from egr_gp.domain.scoring import rover_poi_distances


@dataclass
class FeatureConfig:
    """Which feature map, and its parameters (also the Hydra ``features`` schema).

    Attributes:
        kind: a key of :data:`FEATURE_MAPS`.
        count_radius, count_cap: ``position_count``'s neighbourhood radius and count cap.
        distance_cap: ``poi_relative``: distances beyond this many radii fold onto it.
        coupling_cap: ``poi_relative``: counts beyond this many couplings fold onto it.
    """

    kind: str = "position_count"
    count_radius: float = 5.0
    count_cap: int = 0
    distance_cap: float = 2.0
    coupling_cap: float = 2.0


class PoiSites(NamedTuple):
    """The POIs a map reads (broadcastable to the positions' batch dimensions).

    Attributes:
        pois: ``[..., P, 2]``; radius: ``[..., P]``; coupling: ``[..., P]``.
    """

    pois: Tensor
    radius: Tensor
    coupling: Tensor

    @classmethod
    def from_layout(cls, layout: Any, steps: int = 1) -> PoiSites:
        """A :class:`~egr_gp.domain.layouts.Layout` of B worlds, each repeated for ``steps``
        steps: ``[B * steps, P, ...]``, world-major (the flattening of ``[B, T, N, 2]``)."""

        def rep(x: Tensor) -> Tensor:
            return x.repeat_interleave(steps, dim=0) if steps > 1 else x

        return cls(rep(layout.pois), rep(layout.radius), rep(layout.coupling))


class TeamStates(NamedTuple):
    """Every rover's local state in ``z`` and in each rover's counterfactuals.

    Attributes:
        z: ``[..., N, D]``.
        minus: ``[..., N, N, D]``: ``[..., i, j]`` is rover ``j``'s state in ``z_{-i}``.
        minus_weight: ``[N, N]`` each term's multiplicity in ``z_{-i}`` (``1 - eye``).
        plus: ``[..., N, K, N, D]``: ``[..., i, n - 1, j]`` is rover ``j``'s state in rover
            ``i``'s ``z_{+n}`` (the ``n`` copies share rover ``i``'s).
        plus_weight: ``[N, K, N]`` multiplicities: ``1 + n`` for ``j = i``, else 1.
    """

    z: Tensor
    minus: Tensor
    minus_weight: Tensor
    plus: Tensor
    plus_weight: Tensor


class TeamCounts(NamedTuple):
    """A count map's team states before they are spelled out (:meth:`CountFeatureMap.
    team_counts`): the states of any rover's ``z_{+n}`` on demand, the same numbers as
    :class:`TeamStates`' ``plus`` at those entries (for a caller that reads a few of them).

    Attributes:
        count: ``[..., N]`` every rover's count in ``z``; by_i: ``[..., N, N]``, ``[..., i, j]``
            whether rover ``i`` counts in rover ``j``'s count; ctx: the map's per-rover context.
        fmap: the map (its ``_encode``).
    """

    count: Tensor
    by_i: Tensor
    ctx: tuple[Any, ...]
    fmap: Any

    def z(self) -> Tensor:
        """``[..., N, D]`` every rover's state in ``z`` (:class:`TeamStates`' ``z``)."""
        return self.fmap._encode(self.ctx, self.count)

    def minus(self) -> Tensor:
        """``[..., N, N, D]`` every rover's state in each ``z_{-i}`` (``TeamStates.minus``)."""
        return self.fmap._encode(self.ctx, self.count.unsqueeze(-2) - self.by_i)

    def weights(self, max_partners: int) -> tuple[Tensor, Tensor]:
        """``(minus_weight [N, N], plus_weight [N, K, N])``: :class:`TeamStates`' multiplicities."""
        count = self.count
        n = torch.arange(1, max_partners + 1, dtype=count.dtype, device=count.device)
        eye = torch.eye(count.shape[-1], dtype=count.dtype, device=count.device)
        return 1 - eye, 1 + n[None, :, None] * eye[:, None, :]

    def plus(self, n: int) -> Tensor:
        """``[..., N, N, D]`` every rover's ``z_{+n}`` (``[..., i, j]``: rover ``j``'s state)."""
        shift = torch.tensor(float(n), dtype=self.count.dtype, device=self.count.device)
        return self.fmap._encode(self.ctx, self.count.unsqueeze(-2) + shift * self.by_i)

    def shifted(self, n: int, rows: Tensor | None = None) -> Tensor:
        """``[..., N, D]`` every rover's state with its count shifted by ``n`` (``[Q, N, D]`` at
        the flattened batch rows ``rows``): rover ``j``'s state in each ``z_{+n}`` (``n > 0``)
        or ``z_{-i}`` (``n = -1``) of a rover ``i`` that counts in ``j``'s count (``by_i[i,
        j]``), the same numbers as :meth:`plus` and :meth:`minus` there."""
        count, ctx = (self.count, self.ctx) if rows is None else self._at_rows(rows)
        shift = torch.tensor(float(n), dtype=count.dtype, device=count.device)
        return self.fmap._encode(ctx, count + shift)

    def _at_rows(self, rows: Tensor) -> tuple[Tensor, tuple[Any, ...]]:
        """``(count [Q, N], ctx)`` at the flattened batch rows ``rows``."""
        ctx = tuple(
            x.reshape(-1, *x.shape[-2:])[rows] if isinstance(x, Tensor) and x.ndim >= 2 else x
            for x in self.ctx
        )
        return self.count.reshape(-1, self.count.shape[-1])[rows], ctx

    def plus_at(self, n: int, rows: Tensor, agents: Tensor) -> Tensor:
        """``[Q, N, D]`` the ``z_{+n}`` of rover ``agents[q]`` at batch row ``rows[q]`` (the
        batch dimensions flattened)."""
        count, ctx = self._at_rows(rows)
        by_i = self.by_i.reshape(-1, *self.by_i.shape[-2:])
        shift = torch.tensor(float(n), dtype=count.dtype, device=count.device)
        return self.fmap._encode(ctx, count + shift * by_i[rows, agents])


class FeatureMap(ABC):
    """A map from the joint state to every rover's model input and its counterfactuals.

    Args:
        config: the :class:`FeatureConfig` (its range checks run here).
        world: ``(W, H)``; min_dist: the sensors' distance clamp.
    """

    kind: ClassVar[str]
    dim: ClassVar[int]
    needs_obs: ClassVar[bool] = False
    needs_layout: ClassVar[bool] = False
    has_team_states: ClassVar[bool] = False

    def __init__(
        self,
        config: FeatureConfig | None = None,
        *,
        world: tuple[float, float] = (30.0, 30.0),
        min_dist: float = 1.0,
    ) -> None:
        self.config = config if config is not None else FeatureConfig(kind=self.kind)
        self.validate(self.config)
        self.world, self.min_dist = (float(world[0]), float(world[1])), float(min_dist)

    positive: ClassVar[tuple[str, ...]] = ()  # the config fields this map needs > 0

    @classmethod
    def validate(cls, cfg: FeatureConfig) -> None:
        """Raise a ValueError naming the first out-of-range field this map reads."""
        for name in cls.positive:
            if not getattr(cfg, name) > 0:
                raise ValueError(f"features.{name} must be > 0, got {getattr(cfg, name)!r}")

    def _inputs(self, obs: Tensor | None, layout: Any) -> PoiSites | None:
        if self.needs_obs and obs is None:
            raise ValueError(f"features.kind={self.kind!r} needs the sensor observations")
        if not self.needs_layout:
            return None
        if layout is None:
            raise ValueError(
                f"features.kind={self.kind!r} needs the POIs (layout=, e.g. the rollout's layout)"
            )
        return PoiSites(layout.pois, layout.radius, layout.coupling)

    @abstractmethod
    def __call__(
        self, positions: Tensor, obs: Tensor | None, max_partners: int, *, layout: Any = None
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Features of the joint state, of ``z_{-i}`` and of ``z_{+n}`` for every agent.

        Args:
            positions: ``[..., N, 2]``; obs: ``[..., N, 8]`` (for ``needs_obs`` maps).
            max_partners: K.
            layout: :class:`PoiSites` or a Layout (``pois``, ``radius``, ``coupling``), for
                ``needs_layout`` maps.

        Returns:
            ``(x [..., N, D], x_minus [..., N, D], x_plus [..., N, K, D])``.
        """

    def states(
        self, positions: Tensor, obs: Tensor | None, max_partners: int, *, layout: Any = None
    ) -> Tensor:
        """``x [..., N, D]``, the features of the joint state alone (:meth:`__call__`'s first
        output, the same numbers), for a caller that reads no counterfactual (a model's
        observations). A map may compute it for less than :meth:`__call__`."""
        return self(positions, obs, max_partners, layout=layout)[0]

    def team_states(
        self, positions: Tensor, obs: Tensor | None, max_partners: int, *, layout: Any = None
    ) -> TeamStates:
        """Every rover's state in ``z``, ``z_{-i}`` and ``z_{+n}`` (:class:`TeamStates`;
        arguments as in :meth:`__call__`)."""
        raise ValueError(
            f"features.kind={self.kind!r} gives no team states (the other rovers' inputs in "
            f"z_-i are not recomputed); use one of {team_feature_kinds()}"
        )


class CountFeatureMap(FeatureMap):
    """A map whose counterfactuals change only a count: ``member [..., N, N]`` says which rovers
    count in each rover's count (see the module docstring), the rest of a state is fixed."""

    has_team_states = True

    @abstractmethod
    def _parts(
        self, positions: Tensor, sites: PoiSites | None, max_partners: int
    ) -> tuple[Tensor, tuple[Any, ...]]:
        """``(member [..., N, N] in positions' dtype, context)``: the context's tensors are
        per rover, ``[..., N, c]``."""

    @abstractmethod
    def _encode(self, ctx: tuple[Any, ...], count: Tensor) -> Tensor:
        """States ``[..., E, N, D]`` from counts ``[..., E, N]`` (E: any extra dimensions,
        rover last) and the context (broadcast over E)."""

    @staticmethod
    def _over(x: Tensor, count: Tensor) -> Tensor:
        """Per-rover context ``[..., N, c]`` broadcast to ``count``'s ``[..., E, N, c]``."""
        extra = count.ndim - (x.ndim - 1)
        return x.reshape(*x.shape[:-2], *([1] * extra), *x.shape[-2:]).expand(
            *count.shape, x.shape[-1]
        )

    def __call__(self, positions, obs, max_partners, *, layout=None):
        member, ctx = self._parts(positions, self._inputs(obs, layout), max_partners)
        count = member.sum(-1)  # [..., N]
        own = member.diagonal(dim1=-2, dim2=-1)
        n = torch.arange(1, max_partners + 1, dtype=count.dtype, device=count.device)
        plus = count.unsqueeze(-2) + n[:, None] * own.unsqueeze(-2)  # [..., K, N]
        counts = torch.cat([(count - own).unsqueeze(-2), count.unsqueeze(-2), plus], dim=-2)
        # [..., K + 2, N]: z_{-i}, z, z_{+n}
        feats = self._encode(ctx, counts).movedim(-3, -2)  # [..., N, K + 2, D]
        return feats[..., 1, :], feats[..., 0, :], feats[..., 2:, :]

    def states(self, positions, obs, max_partners, *, layout=None):
        # z's counts alone: the encoding is elementwise over its extra dimension, so this is
        # __call__'s x to the bit without its K + 1 counterfactual rows (a tenth of the work at
        # K = 19)
        member, ctx = self._parts(positions, self._inputs(obs, layout), max_partners)
        return self._encode(ctx, member.sum(-1).unsqueeze(-2)).squeeze(-3)

    def team_counts(self, positions, obs, max_partners, *, layout=None) -> TeamCounts:
        """The counts the team states are made of (:class:`TeamCounts`; arguments as in
        :meth:`team_states`)."""
        member, ctx = self._parts(positions, self._inputs(obs, layout), max_partners)
        return TeamCounts(member.sum(-1), member.transpose(-1, -2), ctx, self)

    def team_states(self, positions, obs, max_partners, *, layout=None):
        tc = self.team_counts(positions, obs, max_partners, layout=layout)
        count, by_i, ctx = tc.count, tc.by_i, tc.ctx  # by_i[..., i, j] = member[j, i]
        n = torch.arange(1, max_partners + 1, dtype=count.dtype, device=count.device)
        plus = count[..., None, None, :] + n[:, None] * by_i.unsqueeze(-2)  # [..., N, K, N]
        minus_weight, plus_weight = tc.weights(max_partners)
        return TeamStates(tc.z(), tc.minus(), minus_weight, self._encode(ctx, plus), plus_weight)


class PositionCount(CountFeatureMap):
    """``position_count`` (see the module docstring)."""

    kind, dim = "position_count", 3
    positive = ("count_radius",)

    @classmethod
    def validate(cls, cfg):
        super().validate(cfg)
        if cfg.count_cap < 0:
            raise ValueError(f"features.count_cap must be >= 0, got {cfg.count_cap!r}")

    def _parts(self, positions, sites, max_partners):
        d = torch.cdist(positions, positions)  # [..., N, N]
        member = (d < self.config.count_radius).to(positions.dtype)  # the agent included
        wh = torch.tensor(self.world, dtype=positions.dtype, device=positions.device)
        return member, (positions / wh, positions.shape[-2] + max_partners)

    def _encode(self, ctx, count):
        xy, denom = ctx
        cap = self.config.count_cap
        k = count.clamp(max=cap) / cap if cap else count / denom
        return torch.cat([self._over(xy, count), k.unsqueeze(-1)], dim=-1)


class PoiRelative(CountFeatureMap):
    """``poi_relative`` (see the module docstring)."""

    kind, dim = "poi_relative", 3
    needs_layout = True
    positive = ("distance_cap", "coupling_cap")

    def _parts(self, positions, sites, max_partners):
        d = rover_poi_distances(positions, sites.pois.to(positions))  # [..., P, N]
        batch, n_rovers = d.shape[:-2], d.shape[-1]
        radius = sites.radius.to(positions).expand(*batch, d.shape[-2])
        coupling = sites.coupling.to(positions).expand(*batch, d.shape[-2])
        scaled, nearest = (d / radius.unsqueeze(-1)).min(dim=-2)  # [..., N]
        r = radius.gather(-1, nearest)
        dist = d.gather(-2, nearest.unsqueeze(-1).expand(*nearest.shape, n_rovers))  # [.., j, l]
        member = (dist < r.unsqueeze(-1)).to(positions.dtype)
        inside = member.diagonal(dim1=-2, dim2=-1)
        u = scaled.clamp(max=self.config.distance_cap) / self.config.distance_cap
        return member, (torch.stack([u, inside], dim=-1), coupling.gather(-1, nearest)[..., None])

    def _encode(self, ctx, count):
        fixed, coupling = (self._over(x, count) for x in ctx)
        cap = self.config.coupling_cap
        k = (count.unsqueeze(-1) / coupling).clamp(max=cap) / cap
        return torch.cat([fixed[..., :1], k, fixed[..., 1:]], dim=-1)


class PoiOccupancy(PoiRelative):
    """``poi_occupancy`` (D = 4): ``poi_relative``'s three features and whether the nearest
    POI's coupling is met, ``1{k >= c_p}``, as a fourth: a step the kernel sees as such, so that
    a ``z_{+n}`` that completes the coupling moves the state across it rather than along the
    count's trend (the count feature itself is smooth in the kernel)."""

    kind, dim = "poi_occupancy", 4

    def _encode(self, ctx, count):
        states = super()._encode(ctx, count)  # [..., 3]: distance, count, inside
        coupling = self._over(ctx[1], count)
        met = (count.unsqueeze(-1) >= coupling).to(states.dtype)
        return torch.cat([states, met], dim=-1)


class Sensors(FeatureMap):
    """``sensors`` (see the module docstring)."""

    kind, dim = "sensors", 8
    needs_obs = True

    def __call__(self, positions, obs, max_partners, *, layout=None):
        self._inputs(obs, layout)
        shifts = torch.arange(-1, max_partners + 1, dtype=positions.dtype, device=positions.device)
        self_term = (1.0 + shifts) / (4 * self.min_dist)  # [K + 2]: -1 no self, 0 self, n: +n
        rovers = obs[..., 4:].unsqueeze(-2) + self_term[:, None]  # [..., N, K + 2, 4]
        pois = obs[..., :4].unsqueeze(-2).expand_as(rovers)
        raw = torch.cat([pois, rovers], dim=-1)
        feats = raw / (1 + raw)
        return feats[..., 1, :], feats[..., 0, :], feats[..., 2:, :]


FEATURE_MAPS: dict[str, type[FeatureMap]] = {}


def register_feature_map(kind: str, cls: type[FeatureMap] | None = None, *, replace: bool = False):
    """Register a :class:`FeatureMap` subclass as ``reward.features.kind=<kind>``; with ``cls``
    left out, a class decorator (``@register_feature_map("mine")``).

    The class sets ``dim`` (D, an int >= 1), implements ``__call__`` (and ``team_states`` with
    ``has_team_states = True`` for the team models), declares ``needs_obs`` / ``needs_layout``,
    and reads its parameters from :class:`FeatureConfig` (``validate`` checks them). Its
    ``kind`` is set to ``kind``.

    Returns:
        ``cls`` (or the decorator).
    """
    if cls is None:
        return lambda c: register_feature_map(kind, c, replace=replace)
    if not isinstance(kind, str) or not kind.isidentifier():
        raise ValueError(f"a feature map kind must be a name such as 'my_map', got {kind!r}")
    if not (isinstance(cls, type) and issubclass(cls, FeatureMap)):
        raise TypeError(f"feature map {kind!r} must be a FeatureMap subclass, got {cls!r}")
    dim = getattr(cls, "dim", None)
    if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
        raise ValueError(f"feature map {kind!r} must set dim (an int >= 1), got {dim!r}")
    if kind in FEATURE_MAPS and not replace:
        raise ValueError(f"feature map kind {kind!r} is already registered; pass replace=True")
    cls.kind = kind
    FEATURE_MAPS[kind] = cls
    return cls


for _cls in (PositionCount, Sensors, PoiRelative, PoiOccupancy):
    register_feature_map(_cls.kind, _cls)


def feature_kinds() -> tuple[str, ...]:
    """Every registered feature map kind."""
    return tuple(FEATURE_MAPS)


def team_feature_kinds() -> tuple[str, ...]:
    """The registered kinds whose maps give team states (``has_team_states``)."""
    return tuple(k for k, c in FEATURE_MAPS.items() if c.has_team_states)


def feature_map_class(kind: str) -> type[FeatureMap]:
    """The registered class of ``kind`` (a ValueError naming ``features.kind`` otherwise)."""
    if kind not in FEATURE_MAPS:
        raise ValueError(f"features.kind must be one of {feature_kinds()}, got {kind!r}")
    return FEATURE_MAPS[kind]


def validate_feature_config(cfg: FeatureConfig) -> None:
    """Raise a ValueError naming the first out-of-range field of ``cfg``'s map."""
    feature_map_class(cfg.kind).validate(cfg)


def make_feature_map(
    cfg: FeatureConfig, *, world: tuple[float, float], min_dist: float = 1.0
) -> FeatureMap:
    """The map ``cfg.kind`` configured by ``cfg``."""
    return feature_map_class(cfg.kind)(cfg, world=world, min_dist=min_dist)


def feature_dim(kind: str) -> int:
    return feature_map_class(kind).dim


def counterfactual_features(
    cfg: FeatureConfig,
    positions: Tensor,
    obs: Tensor | None,
    max_partners: int,
    *,
    world: tuple[float, float],
    min_dist: float = 1.0,
    layout: Any = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Features of the joint state, of ``z_{-i}`` and of ``z_{+n}`` for every agent (the map
    ``cfg.kind``, :meth:`FeatureMap.__call__`).

    Args:
        positions: ``[B, N, 2]`` rover positions.
        obs: ``[B, N, 8]`` sensor values (needed for ``sensors``).
        max_partners: the largest n.
        world: ``(W, H)``; min_dist: the sensors' distance clamp.
        layout: the POIs (:class:`PoiSites` or a Layout, batch ``[B]``; for ``poi_relative``).

    Returns:
        ``(x [B, N, D], x_minus [B, N, D], x_plus [B, N, K, D])`` (K = ``max_partners``).
    """
    fmap = make_feature_map(cfg, world=world, min_dist=min_dist)
    return fmap(positions, obs, max_partners, layout=layout)
