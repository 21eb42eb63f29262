"""The system reward G, the difference reward D and D++ of the tightly coupled rover domain.

Pure functions, batched over any leading dimensions. Conventions (docs/domain.md):

* POI ``k`` at one joint state scores ``V_k / mean(d_1 .. d_c)`` (``score="mean_closest"``, paper
  eq. 7) or ``V_k / max(min_dist^2, d_1^2)`` (``score="closest_sq"``, the lab's 2018 domain), where
  ``d_1 <= ... <= d_c`` are the distances of the ``c = c_k`` closest rovers, each clamped below at
  ``min_dist``, and only if all ``c`` of them are strictly inside the radius (``d < r_k``, tested on
  the raw distance). Otherwise it scores 0. ``G(z) = sum_k s_k(z)``.
* Over an episode a POI counts once, at its best step: ``G = sum_k max_t s_k(z_t)``; the start
  positions (t = 0) count only with ``include_start=True``.
* ``D_i = G(z) - G(z_{-i})`` removes rover ``i`` (for the whole trajectory in the episode form).
* ``D++(i, n) = (G(z_{+n}) - G(z)) / n`` adds ``n`` copies of rover ``i`` at its own position.

Every function checks its arguments (:mod:`egr_gp.domain.checks`) and then runs the closed-form
kernels of :mod:`egr_gp.domain.scoring`, where all rovers and all ``n`` come from one sort per POI.

Shapes: ``...`` any batch dimensions, N rovers, P POIs, K partners, T moves (T + 1 positions
with the start).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from egr_gp.domain import checks, scoring
from egr_gp.domain.scoring import CounterfactualScores

__all__ = [
    "poi_scores",
    "system_reward",
    "episode_reward",
    "difference_rewards",
    "dpp_rewards",
    "step_difference_rewards",
    "step_dpp_rewards",
    "counterfactual_poi_scores",
    "CounterfactualScores",
]


# ---------------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------------


def poi_scores(
    positions: Any,
    pois: Any,
    values: Any,
    radius: Any,
    coupling: Any,
    *,
    min_dist: float = 1.0,
    score: str = "mean_closest",
) -> Tensor:
    """Per-POI score of one joint state (paper eq. 7).

    Args:
        positions: ``[..., N, 2]`` rover positions.
        pois: ``[..., P, 2]`` POI positions (batch dimensions broadcast with ``positions``).
        values: POI values ``V_k >= 0``: a scalar or ``[..., P]``.
        radius: observation radii ``r_k > 0``: a scalar or ``[..., P]``.
        coupling: rovers needed at once, integers ``c_k >= 1``: a scalar or ``[..., P]``.
            A coupling above N is legal and scores 0.
        min_dist: lower clamp of each distance, > 0.
        score: ``"mean_closest"`` (default) or ``"closest_sq"``.

    Returns:
        ``[..., P]`` scores ``s_k(z) >= 0``.
    """
    args = _prepare(positions, pois, values, radius, coupling, min_dist, score, time_axis=False)
    return scoring.counterfactual_scores(*args, min_dist, score).base


def system_reward(
    positions: Any, pois: Any, values: Any, radius: Any, coupling: Any, **kw
) -> Tensor:
    """System reward ``G(z) = sum_k s_k(z)`` of one joint state.

    Args:
        positions: ``[..., N, 2]``; other arguments as in :func:`poi_scores`.

    Returns:
        ``[...]``.
    """
    return poi_scores(positions, pois, values, radius, coupling, **kw).sum(-1)


def episode_reward(
    trajectory: Any,
    pois: Any,
    values: Any,
    radius: Any,
    coupling: Any,
    *,
    min_dist: float = 1.0,
    score: str = "mean_closest",
    include_start: bool = False,
) -> Tensor:
    """Episode objective ``G = sum_k max_t s_k(z_t)``: each POI counts once, at its best step.

    Args:
        trajectory: ``[..., T+1, N, 2]`` rover positions; index 0 holds the start positions.
        pois: ``[..., P, 2]``; batch dimensions broadcast with the trajectory's (without T).
        values, radius, coupling, min_dist, score: as in :func:`poi_scores`.
        include_start: whether the start positions count (default: only positions after a move).

    Returns:
        ``[...]``.
    """
    args = _prepare(trajectory, pois, values, radius, coupling, min_dist, score, time_axis=True)
    base = scoring.counterfactual_scores(*args, min_dist, score).base  # [..., T+1, P]
    return _best_over_time(base, include_start, time_dim=-2).sum(-1)


def difference_rewards(
    trajectory: Any,
    pois: Any,
    values: Any,
    radius: Any,
    coupling: Any,
    *,
    min_dist: float = 1.0,
    score: str = "mean_closest",
    include_start: bool = False,
) -> Tensor:
    """Episode difference rewards ``D_i = G(z) - G(z_{-i})`` (paper eq. 1, null counterfactual).

    Rover ``i`` is removed for the whole trajectory.

    Args:
        trajectory: ``[..., T+1, N, 2]``; other arguments as in :func:`episode_reward`.

    Returns:
        ``[..., N]``, each >= 0.
    """
    args = _prepare(trajectory, pois, values, radius, coupling, min_dist, score, time_axis=True)
    cf = scoring.counterfactual_scores(*args, min_dist, score, removed=True)
    g = _best_over_time(cf.base, include_start, time_dim=-2).sum(-1)  # [...]
    g_minus = _best_over_time(cf.removed, include_start, time_dim=-3).sum(-2)  # [..., N]
    return g.unsqueeze(-1) - g_minus


def dpp_rewards(
    trajectory: Any,
    pois: Any,
    values: Any,
    radius: Any,
    coupling: Any,
    max_partners: int,
    *,
    min_dist: float = 1.0,
    score: str = "mean_closest",
    include_start: bool = False,
) -> Tensor:
    """Episode D++ rewards ``D++(i, n) = (G(z_{+n}) - G(z)) / n`` for ``n = 1 .. max_partners``.

    The ``n`` copies of rover ``i`` follow rover ``i``'s trajectory and count toward coupling.

    Args:
        trajectory: ``[..., T+1, N, 2]``.
        max_partners: the largest ``n`` (>= 1); the paper's Algorithm 1 uses ``N - 1``.
        other arguments: as in :func:`episode_reward`.

    Returns:
        ``[..., N, max_partners]``; entry ``[..., i, n-1]`` is ``D++(i, n)``, each >= 0.
    """
    max_partners = checks.check_max_partners(max_partners)
    args = _prepare(trajectory, pois, values, radius, coupling, min_dist, score, time_axis=True)
    cf = scoring.counterfactual_scores(*args, min_dist, score, max_partners=max_partners)
    g = _best_over_time(cf.base, include_start, time_dim=-2).sum(-1)  # [...]
    g_plus = cf.added.map(lambda x: _best_over_time(x, include_start, time_dim=-3).sum(-2)).full()
    return (g_plus - g[..., None, None]) / _partner_counts(max_partners, g_plus)


def step_difference_rewards(
    positions: Any,
    pois: Any,
    values: Any,
    radius: Any,
    coupling: Any,
    *,
    min_dist: float = 1.0,
    score: str = "mean_closest",
) -> Tensor:
    """Per-step difference rewards ``D_i(z) = G(z) - G(z_{-i})`` of one joint state.

    Args:
        positions: ``[..., N, 2]``; other arguments as in :func:`poi_scores`.

    Returns:
        ``[..., N]``.
    """
    args = _prepare(positions, pois, values, radius, coupling, min_dist, score, time_axis=False)
    cf = scoring.counterfactual_scores(*args, min_dist, score, removed=True)
    return cf.base.sum(-1).unsqueeze(-1) - cf.removed.sum(-2)


def step_dpp_rewards(
    positions: Any,
    pois: Any,
    values: Any,
    radius: Any,
    coupling: Any,
    max_partners: int,
    *,
    min_dist: float = 1.0,
    score: str = "mean_closest",
) -> Tensor:
    """Per-step D++ rewards ``(G(z_{+n}) - G(z)) / n`` of one joint state, all rovers and all n.

    Args:
        positions: ``[..., N, 2]``.
        max_partners: the largest ``n`` (>= 1).
        other arguments: as in :func:`poi_scores`.

    Returns:
        ``[..., N, max_partners]``.
    """
    max_partners = checks.check_max_partners(max_partners)
    args = _prepare(positions, pois, values, radius, coupling, min_dist, score, time_axis=False)
    cf = scoring.counterfactual_scores(*args, min_dist, score, max_partners=max_partners)
    g_plus = cf.added.map(lambda x: x.sum(-2)).full()  # [..., N, n]
    return (g_plus - cf.base.sum(-1)[..., None, None]) / _partner_counts(max_partners, g_plus)


def counterfactual_poi_scores(
    positions: Any,
    pois: Any,
    values: Any,
    radius: Any,
    coupling: Any,
    *,
    max_partners: int | None = None,
    removed: bool = True,
    min_dist: float = 1.0,
    score: str = "mean_closest",
) -> CounterfactualScores:
    """Per-POI scores of one joint state, without each rover and with n copies of each rover.

    The building block of D and D++ (and of oracle reward models): with these per-POI scores a
    caller can form per-step or best-step objectives as it needs.

    Args:
        positions: ``[..., N, 2]``.
        max_partners: the largest number of copies to add, or None for no additions.
        removed: whether to compute the removal counterfactuals.
        other arguments: as in :func:`poi_scores`.

    Returns:
        :class:`CounterfactualScores` with ``base [..., P]``, ``removed [..., N, P]`` and
        ``added [..., N, max_partners, P]``.
    """
    if max_partners is not None:
        max_partners = checks.check_max_partners(max_partners)
    args = _prepare(positions, pois, values, radius, coupling, min_dist, score, time_axis=False)
    cf = scoring.counterfactual_scores(
        *args, min_dist, score, removed=removed, max_partners=max_partners or 0
    )
    # Kernels work POI-major ([..., P, N, n]); expose rover-major views.
    return CounterfactualScores(
        base=cf.base,
        removed=None if cf.removed is None else cf.removed.movedim(-2, -1),
        added=None if cf.added is None else cf.added.full().movedim(-3, -1),
    )


def _partner_counts(max_partners: int, like: Tensor) -> Tensor:
    return torch.arange(1, max_partners + 1, dtype=like.dtype, device=like.device)


def _best_over_time(scores: Tensor, include_start: bool, time_dim: int) -> Tensor:
    """Max over the time dimension, skipping t = 0 unless ``include_start``."""
    if not include_start:
        if scores.shape[time_dim] < 2:
            raise ValueError(
                "trajectory must hold the start and at least one move (T+1 >= 2) unless "
                f"include_start=True, got {scores.shape[time_dim]} time step(s)"
            )
        scores = scores.narrow(time_dim, 1, scores.shape[time_dim] - 1)
    return scores.amax(dim=time_dim)


def _prepare(
    positions: Any,
    pois: Any,
    values: Any,
    radius: Any,
    coupling: Any,
    min_dist: float,
    score: str,
    *,
    time_axis: bool,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Check and convert the arguments; returns ``(d [..., P, N], values, radius, coupling)``.

    With ``time_axis`` the points are a trajectory ``[..., T+1, N, 2]`` and the POI arguments
    gain a broadcast time dimension.
    """
    name = "trajectory" if time_axis else "positions"
    pos = checks.as_points(positions, name)
    if time_axis and pos.ndim < 3:
        raise ValueError(f"trajectory must have shape [..., T+1, N, 2], got {tuple(pos.shape)}")
    if pos.shape[-2] < 1:
        raise ValueError(f"{name} must hold at least one rover, got shape {tuple(pos.shape)}")
    p = checks.as_points(pois, "pois", pos.dtype)
    n_pois = p.shape[-2]
    checks.check_positive(min_dist, "min_dist")
    checks.check_score(score)
    vals = checks.as_per_poi(values, "values", n_pois, pos.dtype, minimum=0.0)
    rad = checks.as_per_poi(radius, "radius", n_pois, pos.dtype, minimum=0.0, strict=True)
    coup = checks.as_coupling(coupling, n_pois)
    if time_axis:
        p, vals, rad, coup = (
            p.unsqueeze(-3),
            vals.unsqueeze(-2),
            rad.unsqueeze(-2),
            coup.unsqueeze(-2),
        )
    batch = checks.broadcast_batch(
        {
            name: pos.shape[:-2],
            "pois": p.shape[:-2],
            "values": vals.shape[:-1],
            "radius": rad.shape[:-1],
            "coupling": coup.shape[:-1],
        }
    )
    d = scoring.rover_poi_distances(pos, p)
    d = d.expand(*batch, *d.shape[-2:])
    return d, vals.expand(*batch, n_pois), rad.expand(*batch, n_pois), coup.expand(*batch, n_pois)
