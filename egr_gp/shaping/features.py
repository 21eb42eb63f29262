"""Feature maps: what a reward model sees, and how the counterfactuals of eqs. 11-12 enter it.

The paper does not say which input a GP reward model takes, nor how removing the agent
(``z_{-i}``) or adding ``n`` partners (``z_{+n}``) is expressed in it. Two maps are offered; both
are agent-local (an agent's own position and what its sensors could count), both scale every
feature into [0, 1] with fixed bounds (so kernels and inducing points live in the unit cube):

* ``position_count`` (default, D = 3): ``[x / W, y / H, k / k_max]`` with ``k`` the number of
  rovers within ``count_radius`` of the agent, the agent included. ``z_{-i}``: ``k - 1`` at the
  same position (the agent's neighbourhood without it); ``z_{+n}``: ``k + n`` (the partners stand
  where the agent stands and count toward coupling, as in the spec). ``k_max = N + n_max``.
  Default because the coupling test is a count of rovers near a POI: with the count as an input
  axis the GP can learn "reward appears at this place once k reaches c", and a 3-D input is where
  an exact or sparse GP with few points generalises well. ``count_cap`` > 0 bounds the count:
  ``min(k, cap) / cap``, so that ``z_{+n}`` never leaves the counts the data can reach (with
  the cap at the coupling, every count that can change an observation is represented and the
  ones beyond, which cannot, fold onto it).
* ``sensors`` (D = 8): the 8 sensor values, squashed by ``v / (1 + v)``. Rover channels count the
  agent itself as a rover at distance ``min_dist`` spread equally over the 4 quadrants; ``z_{-i}``
  drops that self term, ``z_{+n}`` adds ``n`` more such terms (partners at the agent's position).

Shapes: B worlds, N = A rovers, K partners (n = 1 .. K), D features.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

FEATURE_MAPS = ("position_count", "sensors")


@dataclass
class FeatureConfig:
    """Which feature map, and its parameters (also the Hydra ``features`` schema)."""

    kind: str = "position_count"
    count_radius: float = 5.0
    count_cap: int = 0


def feature_dim(kind: str) -> int:
    if kind == "position_count":
        return 3
    if kind == "sensors":
        return 8
    raise ValueError(f"features.kind must be one of {FEATURE_MAPS}, got {kind!r}")


def counterfactual_features(
    cfg: FeatureConfig,
    positions: Tensor,
    obs: Tensor | None,
    max_partners: int,
    *,
    world: tuple[float, float],
    min_dist: float = 1.0,
) -> tuple[Tensor, Tensor, Tensor]:
    """Features of the joint state, of ``z_{-i}`` and of ``z_{+n}`` for every agent.

    Args:
        positions: ``[B, N, 2]`` rover positions.
        obs: ``[B, N, 8]`` sensor values (needed for ``sensors``).
        max_partners: the largest n.
        world: ``(W, H)``; min_dist: the sensors' distance clamp.

    Returns:
        ``(x [B, N, D], x_minus [B, N, D], x_plus [B, N, K, D])`` (K = ``max_partners``).
    """
    n_rovers = positions.shape[-2]
    shifts = torch.arange(-1, max_partners + 1, dtype=positions.dtype, device=positions.device)
    if cfg.kind == "position_count":
        if not cfg.count_radius > 0:
            raise ValueError(f"features.count_radius must be > 0, got {cfg.count_radius!r}")
        if cfg.count_cap < 0:
            raise ValueError(f"features.count_cap must be >= 0, got {cfg.count_cap!r}")
        d = torch.cdist(positions, positions)  # [B, N, N]
        count = (d < cfg.count_radius).sum(-1).to(positions.dtype)  # the agent included
        k = count.unsqueeze(-1) + shifts  # [B, N, K + 2]
        if cfg.count_cap:
            k = k.clamp(max=cfg.count_cap) / cfg.count_cap
        else:
            k = k / (n_rovers + max_partners)
        wh = torch.tensor(world, dtype=positions.dtype, device=positions.device)
        xy = (positions / wh).unsqueeze(-2).expand(*k.shape, 2)
        feats = torch.cat([xy, k.unsqueeze(-1)], dim=-1)  # [B, N, K + 2, 3]
    elif cfg.kind == "sensors":
        if obs is None:
            raise ValueError("features.kind='sensors' needs the sensor observations")
        self_term = (1.0 + shifts) / (4 * min_dist)  # [K + 2]: -1 no self, 0 self, n: +n
        rovers = obs[..., 4:].unsqueeze(-2) + self_term[:, None]  # [B, N, K + 2, 4]
        pois = obs[..., :4].unsqueeze(-2).expand_as(rovers)
        raw = torch.cat([pois, rovers], dim=-1)
        feats = raw / (1 + raw)
    else:
        raise ValueError(f"features.kind must be one of {FEATURE_MAPS}, got {cfg.kind!r}")
    return feats[..., 1, :], feats[..., 0, :], feats[..., 2:, :]
