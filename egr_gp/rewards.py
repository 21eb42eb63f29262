"""The system reward G, the difference reward D and D++ of the tightly coupled rover domain.

Pure functions, batched over any leading dimensions. Conventions (``shared/spec/rover-domain.md``):

* POI ``k`` at one joint state scores ``V_k / mean(d_1 .. d_c)`` (``score="mean_closest"``, paper
  eq. 7) or ``V_k / max(min_dist^2, d_1^2)`` (``score="closest_sq"``, the lab's 2018 domain), where
  ``d_1 <= ... <= d_c`` are the distances of the ``c = c_k`` closest rovers, each clamped below at
  ``min_dist``, and only if all ``c`` of them are strictly inside the radius (``d < r_k``, tested on
  the raw distance). Otherwise it scores 0. ``G(z) = sum_k s_k(z)``.
* Over an episode a POI counts once, at its best step: ``G = sum_k max_t s_k(z_t)``; the start
  positions (t = 0) count only with ``include_start=True``.
* ``D_i = G(z) - G(z_{-i})`` removes rover ``i`` (for the whole trajectory in the episode form).
* ``D++(i, n) = (G(z_{+n}) - G(z)) / n`` adds ``n`` copies of rover ``i`` at its own position.

How the counterfactuals are computed: for each POI the rover distances are sorted once. Removing
rover ``i`` (rank ``r``) or inserting ``n`` copies of it only shifts that sorted list, so the
``c``-th distance and the sum of the ``c`` closest follow in closed form from the sorted list and
its prefix sums. All rovers and all ``n`` come out of one vectorised pass; ``G`` is never re-run in
a loop. Ties need no care: equal distances are interchangeable in both statistics.

Shapes use B.. for any batch dimensions, N rovers, P POIs, T moves (T + 1 positions with the start).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from torch import Tensor

from egr_gp import _checks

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


class CounterfactualScores(NamedTuple):
    """Per-POI scores of one joint state and of its counterfactuals.

    Attributes:
        base: ``[..., P]`` scores of the joint state as it is.
        removed: ``[..., N, P]`` scores with rover ``i`` removed (``z_{-i}``), or None.
        added: ``[..., N, n_max, P]`` scores with ``n`` copies of rover ``i`` added at its position
            (entry ``[..., i, n-1, :]``), or None.
    """

    base: Tensor
    removed: Tensor | None
    added: Tensor | None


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
    return _counterfactual_scores(*args, min_dist, score).base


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
    base = _counterfactual_scores(*args, min_dist, score).base  # [..., T+1, P]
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
    cf = _counterfactual_scores(*args, min_dist, score, removed=True)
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
    max_partners = _checks.check_max_partners(max_partners)
    args = _prepare(trajectory, pois, values, radius, coupling, min_dist, score, time_axis=True)
    cf = _counterfactual_scores(*args, min_dist, score, max_partners=max_partners)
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
    cf = _counterfactual_scores(*args, min_dist, score, removed=True)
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
    max_partners = _checks.check_max_partners(max_partners)
    args = _prepare(positions, pois, values, radius, coupling, min_dist, score, time_axis=False)
    cf = _counterfactual_scores(*args, min_dist, score, max_partners=max_partners)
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
        max_partners = _checks.check_max_partners(max_partners)
    args = _prepare(positions, pois, values, radius, coupling, min_dist, score, time_axis=False)
    cf = _counterfactual_scores(
        *args, min_dist, score, removed=removed, max_partners=max_partners or 0
    )
    # Kernels work POI-major ([..., P, N, n]); expose rover-major views.
    return CounterfactualScores(
        base=cf.base,
        removed=None if cf.removed is None else cf.removed.movedim(-2, -1),
        added=None if cf.added is None else cf.added.full().movedim(-3, -1),
    )


# ---------------------------------------------------------------------------------------------
# Kernels (no argument checks; the environment calls these directly)
# ---------------------------------------------------------------------------------------------


def rover_poi_distances(positions: Tensor, pois: Tensor) -> Tensor:
    """Euclidean distances, POI-major.

    Args:
        positions: ``[..., N, 2]``.
        pois: ``[..., P, 2]``.

    Returns:
        ``[..., P, N]``: entry ``[..., k, j]`` is the distance of rover ``j`` to POI ``k``.
    """
    # x and y planes separately: two [..., P, N] differences instead of one [..., P, N, 2].
    dx = positions[..., 0].unsqueeze(-2) - pois[..., 0].unsqueeze(-1)
    dy = positions[..., 1].unsqueeze(-2) - pois[..., 1].unsqueeze(-1)
    return torch.addcmul(dx * dx, dy, dy).sqrt_()


def scores_from_distances(
    d: Tensor, values: Tensor, radius: Tensor, coupling: Tensor, min_dist: float, score: str
) -> Tensor:
    """Per-POI scores from POI-major distances (the environment's hot path).

    Args:
        d: ``[..., P, N]`` raw rover-POI distances.
        values, radius: ``[..., P]`` floating.
        coupling: ``[..., P]`` long, >= 1.

    Returns:
        ``[..., P]``.
    """
    return _counterfactual_scores(d, values, radius, coupling, min_dist, score).base


class _Added(NamedTuple):
    """Addition counterfactuals stored compactly (internal).

    ``D++`` with ``n`` copies differs from the case "rover i is the c-th closest" only while
    ``n < c - rank - 1``, which needs ``n <= max(c) - 2``. So the scores for ``n = 1 .. h``
    (``h = min(max_partners, max(c) - 2)``) are stored in ``head`` ``[h, ..., P, N]`` (n first, so
    that reductions over the trailing dimensions apply to head and tail alike), and the scores
    for every ``n > h``, which do not depend on ``n``, once in ``tail`` ``[..., P, N]``.
    """

    head: Tensor
    tail: Tensor
    max_partners: int

    def map(self, fn) -> _Added:
        """Apply a reduction over trailing (non-n) dimensions to head and tail."""
        return _Added(fn(self.head), fn(self.tail), self.max_partners)

    def full(self) -> Tensor:
        """The dense tensor ``[..., max_partners]`` (n last)."""
        rest = self.tail.unsqueeze(0).expand(
            self.max_partners - self.head.shape[0], *self.tail.shape
        )
        return torch.cat([self.head, rest], dim=0).movedim(0, -1)


def _counterfactual_scores(
    d: Tensor,
    values: Tensor,
    radius: Tensor,
    coupling: Tensor,
    min_dist: float,
    score: str,
    *,
    removed: bool = False,
    max_partners: int = 0,
) -> CounterfactualScores:
    """Base, removal and addition scores, POI-major (see :func:`_counterfactual_dense`).

    A POI with no rover strictly inside its radius scores 0 in every counterfactual (removing a
    rover or copying one adds nobody inside). Rewards are sparse, so when most POIs are inactive
    only the active ones are computed and the rest filled with zeros; the result is the same.
    """
    n_rovers = d.shape[-1]
    lead = d.shape[:-1]  # [..., P]
    rows_d = d.reshape(-1, n_rovers)
    rows_radius = radius.reshape(-1)
    active = (rows_d < rows_radius.unsqueeze(-1)).any(-1).nonzero().squeeze(-1)
    if active.numel() > rows_d.shape[0] // 2:
        return _counterfactual_dense(
            d, values, radius, coupling, min_dist, score, removed=removed, max_partners=max_partners
        )
    sub = _counterfactual_dense(
        rows_d.index_select(0, active),
        values.reshape(-1).index_select(0, active),
        rows_radius.index_select(0, active),
        coupling.reshape(-1).index_select(0, active),
        min_dist,
        score,
        removed=removed,
        max_partners=max_partners,
    )

    def fill(x: Tensor, dim: int) -> Tensor:  # rows of ``x`` along ``dim`` back among all rows
        shape = list(x.shape)
        shape[dim] = rows_d.shape[0]
        return x.new_zeros(shape).index_copy_(dim, active, x)

    base = fill(sub.base, 0).view(lead)
    out_removed = None if sub.removed is None else fill(sub.removed, 0).view(*lead, n_rovers)
    out_added = None
    if sub.added is not None:
        head = fill(sub.added.head, 1).view(-1, *lead, n_rovers)
        tail = fill(sub.added.tail, 0).view(*lead, n_rovers)
        out_added = _Added(head, tail, max_partners)
    return CounterfactualScores(base, out_removed, out_added)


def _counterfactual_dense(
    d: Tensor,
    values: Tensor,
    radius: Tensor,
    coupling: Tensor,
    min_dist: float,
    score: str,
    *,
    removed: bool = False,
    max_partners: int = 0,
) -> CounterfactualScores:
    """Base, removal and addition scores, POI-major, in one pass over sorted distances.

    Args:
        d: ``[..., P, N]`` raw distances.
        values, radius: ``[..., P]``; coupling: ``[..., P]`` long.
        removed: compute ``removed`` ``[..., P, N]`` (rover ``j`` removed).
        max_partners: compute ``added`` as an :class:`_Added` when > 0.

    Returns:
        :class:`CounterfactualScores` in POI-major layout (note: not the public rover-major one),
        with ``added`` an :class:`_Added`.
    """
    n_rovers = d.shape[-1]
    s, order = torch.sort(d, dim=-1)  # ascending: s[..., k, 0] is the closest rover
    # s_pad[..., N] = inf so that "the c-th closest" of too few rovers fails the radius test.
    s_pad = torch.nn.functional.pad(s, (0, 1), value=float("inf"))
    # prefix[..., j] = sum of the j closest clamped distances, j = 0 .. N.
    prefix = torch.nn.functional.pad(torch.cumsum(s.clamp(min=min_dist), dim=-1), (1, 0))
    c = coupling
    mean = score == "mean_closest"
    numer = values * c.to(values.dtype)  # V * c, so that V / mean(d) = V * c / sum(d)
    first_val = values / s[..., 0].clamp(min=min_dist).square()  # closest_sq value if observed

    kth = _take(s_pad, (c - 1).clamp(max=n_rovers))
    base_val = numer / _take(prefix, c.clamp(max=n_rovers)) if mean else first_val
    base = torch.where(kth < radius, base_val, 0.0)

    out_removed = out_added = None
    if not (removed or max_partners):
        return CounterfactualScores(base, None, None)
    rank = torch.empty_like(order).scatter_(
        -1, order, torch.arange(n_rovers, device=d.device).expand_as(order)
    )  # rank[..., k, j]: position of rover j in POI k's sorted list
    dc = d.clamp(min=min_dist)
    c1 = c.unsqueeze(-1)  # [..., P, 1]
    unchanged = rank >= c1  # rover j is not among the c closest: neither change touches POI k
    if removed:
        # Rover j among the c closest: the (c+1)-th closest moves up; sum = C[c+1] - d_j.
        kth_rm = _take(s_pad, c.clamp(max=n_rovers))
        if mean:
            val_rm = numer.unsqueeze(-1) / (
                _take(prefix, (c + 1).clamp(max=n_rovers)).unsqueeze(-1) - dc
            )
        else:
            second = s_pad[..., 1:2].clamp(min=min_dist)
            first_rm = torch.where(rank == 0, second, s[..., :1].clamp(min=min_dist))
            val_rm = values.unsqueeze(-1) / first_rm.square()
        val_rm = torch.where((kth_rm < radius).unsqueeze(-1), val_rm, 0.0)
        out_removed = torch.where(unchanged, base.unsqueeze(-1), val_rm)
    if max_partners:
        # Case r < c <= r + n + 1: rover j (or a copy) is the c-th closest; sum = C[r] + (c-r) d_j.
        if mean:
            val_b = numer.unsqueeze(-1) / (_take_many(prefix, rank) + (c1 - rank) * dc)
        else:
            val_b = first_val.unsqueeze(-1).expand_as(d)
        val_b = torch.where(d < radius.unsqueeze(-1), val_b, 0.0)
        tail = torch.where(unchanged, base.unsqueeze(-1), val_b)  # [..., P, N]
        n_head = min(max_partners, max(int(c.max()) - 2, 0)) if c.numel() else 0
        head = tail.new_empty((0, *tail.shape))
        if n_head:
            # Case c > r + n + 1: the c-th closest is s[c-1-n]; sum = C[c-n] + n d_j.
            n = torch.arange(1, n_head + 1, device=d.device).view(n_head, *([1] * c.ndim))
            kth_c = _take(s_pad.expand(n_head, *s_pad.shape), (c - 1 - n).clamp(0, n_rovers))
            inside_c = (kth_c < radius).unsqueeze(-1)  # [h, ..., P, 1]
            n = n.unsqueeze(-1)  # [h, 1.., 1, 1]
            if mean:
                sum_c = _take(
                    prefix.expand(n_head, *prefix.shape), (c - n.squeeze(-1)).clamp(0, n_rovers)
                )
                val_c = numer.unsqueeze(-1) / (sum_c.unsqueeze(-1) + n * dc)
                val_c = torch.where(inside_c, val_c, 0.0)
            else:
                val_c = torch.where(inside_c, first_val.unsqueeze(-1), 0.0)
            head = torch.where(n >= c1 - rank - 1, tail, val_c)  # [h, ..., P, N]
        out_added = _Added(head, tail, max_partners)
    return CounterfactualScores(base, out_removed, out_added)


def _take(x: Tensor, idx: Tensor) -> Tensor:
    """``x[..., idx[...]]``: x ``[..., L]``, idx ``[...]`` -> ``[...]``."""
    return x.gather(-1, idx.expand(x.shape[:-1]).unsqueeze(-1)).squeeze(-1)


def _take_many(x: Tensor, idx: Tensor) -> Tensor:
    """``x[..., idx[..., m]]``: x ``[..., L]``, idx ``[..., M]`` -> ``[..., M]``."""
    return x.gather(-1, idx.expand(*x.shape[:-1], idx.shape[-1]))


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
    pos = _checks.as_points(positions, name)
    if time_axis and pos.ndim < 3:
        raise ValueError(f"trajectory must have shape [..., T+1, N, 2], got {tuple(pos.shape)}")
    if pos.shape[-2] < 1:
        raise ValueError(f"{name} must hold at least one rover, got shape {tuple(pos.shape)}")
    p = _checks.as_points(pois, "pois", pos.dtype)
    n_pois = p.shape[-2]
    _checks.check_positive(min_dist, "min_dist")
    _checks.check_score(score)
    vals = _checks.as_per_poi(values, "values", n_pois, pos.dtype, minimum=0.0)
    rad = _checks.as_per_poi(radius, "radius", n_pois, pos.dtype, minimum=0.0, strict=True)
    coup = _checks.as_coupling(coupling, n_pois)
    if time_axis:
        p, vals, rad, coup = (
            p.unsqueeze(-3),
            vals.unsqueeze(-2),
            rad.unsqueeze(-2),
            coup.unsqueeze(-2),
        )
    batch = _checks.broadcast_batch(
        {
            name: pos.shape[:-2],
            "pois": p.shape[:-2],
            "values": vals.shape[:-1],
            "radius": rad.shape[:-1],
            "coupling": coup.shape[:-1],
        }
    )
    d = rover_poi_distances(pos, p)
    d = d.expand(*batch, *d.shape[-2:])
    return d, vals.expand(*batch, n_pois), rad.expand(*batch, n_pois), coup.expand(*batch, n_pois)
