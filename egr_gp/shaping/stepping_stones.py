"""Stepping stones: eqs. 11-13 and Algorithm 1 of the paper, vectorised over ``[B, A, K]``.

One implementation serves every reward kind that uses D++; they differ only in where the
counterfactual estimates come from (:mod:`egr_gp.shaping.counterfactuals`):

* the functional form ("D++ with the functional form"): true ``G(z_{-i})``, ``G(z_{+n})``, no std;
* the neural baseline: its mean, no std (so no optimism and no threshold break);
* EGR: a GP's posterior mean and optimistic value at the counterfactual features, and its std.

``D_hat_i = G(z) - G_hat(z_{-i})`` (eq. 11); ``D++_hat(i, n) = (G_hat(z_{+n}) + alpha *
sigma'(z_{+n}) - G(z)) / n`` (eqs. 12-13, ``sigma'`` the clipped or normalised std). Algorithm 1:
if ``D++_hat(N_A - 1) <= D_hat`` return ``D_hat``; else for n = 1 .. N_A - 1: stop if
``sigma(n) < threshold``; return ``D++_hat(n)`` at the first n where ``D++_hat(n) >
D++_hat(n - 1)`` (with ``D++_hat(0) = D_hat``); if none, return ``D_hat``.

Shapes: B worlds (or world-steps), A = N agents, K partners (n = 1 .. K).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import torch
from torch import Tensor

from egr_gp.domain.checks import finite_flag
from egr_gp.domain.scoring import rover_poi_distances
from egr_gp.shaping.acquisition import STD_TRANSFORMS


@dataclass
class ShapingConfig:
    """Algorithm-1 settings (also the Hydra ``reward`` schema's shaping part).

    Attributes:
        alpha: optimism (eq. 12); 0 turns EGR into plain D++ on the GP mean.
        std_transform: ``clip`` (the paper) or ``normalize``.
        std_range: ``[lo, hi]`` of the clip (paper: [0.4, 1.2]) or of the normalised std.
        threshold: Algorithm 1's break when ``sigma(n) < threshold`` (raw std, reward units);
            the paper gives no value, 0 never breaks.
        max_partners: the largest n; None means N_A - 1 as in the paper.
        std_units: ``absolute`` (the paper: the clip range is in reward units) or
            ``reward_scale`` (the range is in units of the model's reward scale, the RMS of the
            rewards it holds, so that the floor ``alpha * lo`` stays proportionate when rewards
            are small).
        estimated_g: learned models only: take ``G(z)`` from the model too, eq. 4's
            ``G_hat(z) - G_hat(z_{-i})`` and ``(G_hat'(z_{+n}) - G_hat(z)) / n``, instead of the
            broadcast ``G(z)`` of eqs. 11-12.
        stones_near_pois: learned models only: stepping stones only where the rover's largest
            POI-quadrant sensor density (sum of V / d in a quadrant) is at least this (sec. 4.2,
            "near POIs"); 0 everywhere. A density: its meaning moves with the world's number of
            POIs, their values and the world's size (the other POIs' background).
        stones_within_radii: learned models only: stepping stones only where the rover is within
            this many observation radii of some POI (``min_p d_p / r_p <= k``, the same
            distance as the ``poi_relative`` features'); 0 everywhere. Stated in each POI's own
            radius, so one value means the same on every world (the rule a coupling sweep can
            share without tuning per coupling). Not with ``stones_near_pois``.
    """

    alpha: float = 1.0
    std_transform: str = "clip"
    std_range: list[float] = field(default_factory=lambda: [0.4, 1.2])
    threshold: float = 0.0
    max_partners: int | None = None
    std_units: str = "absolute"
    estimated_g: bool = False
    stones_near_pois: float = 0.0
    stones_within_radii: float = 0.0

    @property
    def stones_somewhere(self) -> bool:
        """Whether a rule limits the stepping stones to some rover-steps."""
        return self.stones_near_pois > 0 or self.stones_within_radii > 0


def stones_on(
    shaping: ShapingConfig, positions: Tensor, obs: Tensor | None, sites: Any = None
) -> Tensor | None:
    """``[..., N]`` bool, the rover-steps where stepping stones are on, or None (everywhere).

    Args:
        positions: ``[..., N, 2]`` (read by ``stones_within_radii``); obs: ``[..., N, 8]`` the
            sensors (read by ``stones_near_pois``).
        sites: the POIs (``pois [..., P, 2]``, ``radius [..., P]``; a
            :class:`~egr_gp.shaping.features.PoiSites`), for ``stones_within_radii``.
    """
    if shaping.stones_near_pois > 0:
        return obs[..., :4].amax(-1) >= shaping.stones_near_pois
    if shaping.stones_within_radii > 0:
        if sites is None:
            raise ValueError("reward.stones_within_radii needs the POIs (the rollout's layout)")
        d = rover_poi_distances(positions, sites.pois.to(positions))  # [..., P, N]
        radius = sites.radius.to(positions).unsqueeze(-1)  # [..., P, 1]
        return (d / radius).amin(-2) <= shaping.stones_within_radii
    return None


def validate_shaping_config(cfg: ShapingConfig) -> None:
    if not cfg.alpha >= 0:
        raise ValueError(f"reward.alpha must be >= 0, got {cfg.alpha!r}")
    if cfg.std_transform not in STD_TRANSFORMS:
        raise ValueError(
            f"reward.std_transform must be one of {STD_TRANSFORMS}, got {cfg.std_transform!r}"
        )
    if len(cfg.std_range) != 2:
        raise ValueError(
            f"reward.std_range must be [lo, hi] (two numbers), got {list(cfg.std_range)}"
        )
    lo, hi = cfg.std_range
    if not 0 <= lo <= hi:
        raise ValueError(
            f"reward.std_range must be [lo, hi] with 0 <= lo <= hi, got {list(cfg.std_range)}"
        )
    if cfg.std_units not in STD_UNITS:
        raise ValueError(f"reward.std_units must be one of {STD_UNITS}, got {cfg.std_units!r}")
    if not cfg.threshold >= 0:
        raise ValueError(f"reward.threshold must be >= 0, got {cfg.threshold!r}")
    if not cfg.stones_near_pois >= 0:
        raise ValueError(f"reward.stones_near_pois must be >= 0, got {cfg.stones_near_pois!r}")
    if not cfg.stones_within_radii >= 0:
        raise ValueError(
            f"reward.stones_within_radii must be >= 0, got {cfg.stones_within_radii!r}"
        )
    if cfg.stones_near_pois > 0 and cfg.stones_within_radii > 0:
        raise ValueError(
            "reward.stones_near_pois and reward.stones_within_radii are two rules for where the "
            "stepping stones stand: set one of them (the other 0), got "
            f"{cfg.stones_near_pois!r} and {cfg.stones_within_radii!r}"
        )
    if cfg.max_partners is not None and cfg.max_partners < 1:
        raise ValueError(f"reward.max_partners must be >= 1 or null, got {cfg.max_partners!r}")


STD_UNITS = ("absolute", "reward_scale")


def _check_inputs(
    g: Tensor, g_minus: Tensor, g_plus: Tensor, sigma: Tensor | None, threshold, check: bool
) -> None:
    """Algorithm 1's argument checks: shapes and threshold always (no device work), finiteness
    with ``check`` (one host sync for all four tensors together)."""
    tensors = {"g": g, "g_minus": g_minus, "g_plus": g_plus, "sigma": sigma}
    for name, x in tensors.items():
        if x is not None and not isinstance(x, Tensor):
            raise ValueError(f"algorithm1: {name} must be a torch.Tensor, got {type(x).__name__}")
    if g_plus.ndim != 3:
        raise ValueError(f"algorithm1: g_plus must be [B, A, K], got {tuple(g_plus.shape)}")
    b, a, k = g_plus.shape
    if k < 1:
        raise ValueError(f"algorithm1: g_plus must have K >= 1 partners, got {tuple(g_plus.shape)}")
    expected = {"g": (b,), "g_minus": (b, a), "sigma": (b, a, k)}
    for name, shape in expected.items():
        x = tensors[name]
        if x is not None and tuple(x.shape) != shape:
            raise ValueError(
                f"algorithm1: {name} must have shape {list(shape)} to match g_plus "
                f"[B, A, K] = {list(g_plus.shape)}, got {list(x.shape)}"
            )
    try:
        finite = math.isfinite(threshold)
    except TypeError:
        finite = False
    if isinstance(threshold, bool) or not finite:
        raise ValueError(f"algorithm1: threshold must be a finite number, got {threshold!r}")
    if not check:
        return
    present = [(name, x) for name, x in tensors.items() if x is not None]
    # g_plus may hold -inf (stepping stones switched off there); nothing else may be infinite
    ok = torch.stack([finite_flag(x, allow_minus_inf=name == "g_plus") for name, x in present])
    for (name, x), is_ok in zip(present, ok.tolist(), strict=True):  # the one host sync
        if is_ok:
            continue
        if bool(torch.isnan(x).any()):
            raise ValueError(f"algorithm1: {name} holds NaN; a reward model returned NaN estimates")
        allowed = " (only -inf is allowed there: stepping stones off)" if name == "g_plus" else ""
        raise ValueError(
            f"algorithm1: {name} holds inf{allowed}; estimates must be finite, a reward model "
            "returned infinite estimates"
        )


class Shaped(NamedTuple):
    """Output of :func:`algorithm1`.

    Attributes:
        reward: ``[B, A]`` the shaped reward.
        partners: ``[B, A]`` long, the n whose D++ was returned (0: D was returned).
        d: ``[B, A]`` ``D_hat``; dpp: ``[B, A, K]`` ``D++_hat(n)``.
    """

    reward: Tensor
    partners: Tensor
    d: Tensor
    dpp: Tensor


def algorithm1(
    g: Tensor,
    g_minus: Tensor,
    g_plus: Tensor,
    sigma: Tensor | None = None,
    threshold: float = 0.0,
    *,
    check: bool = True,
) -> Shaped:
    """Algorithm 1 for all worlds and agents at once.

    Args:
        g: ``[B]`` the broadcast system reward ``G(z)``.
        g_minus: ``[B, A]`` estimates of ``G(z_{-i})``.
        g_plus: ``[B, A, K]`` optimistic estimates ``G_hat(z_{+n}) + alpha sigma'(z_{+n})``.
        sigma: ``[B, A, K]`` raw posterior std at ``z_{+n}`` for the threshold break, or None
            (models without uncertainty: no break).
        threshold: break when ``sigma(n) < threshold`` (finite).
        check: refuse NaN and inf estimates (``-inf`` is allowed in ``g_plus`` only, where it
            switches stepping stones off); one host sync per call on an accelerator.

    Returns:
        :class:`Shaped`.

    Raises:
        ValueError: if the shapes disagree, ``K = 0``, the threshold is not finite, or (with
            ``check``) an estimate is NaN or infinite (a NaN compares False everywhere, so the
            loop would silently skip it; an inf turns into an inf reward).
    """
    _check_inputs(g, g_minus, g_plus, sigma, threshold, check)
    k = g_plus.shape[-1]
    n = torch.arange(1, k + 1, dtype=g_plus.dtype, device=g_plus.device)
    d = g.unsqueeze(-1) - g_minus
    dpp = (g_plus - g[:, None, None]) / n
    early = dpp[..., -1] <= d  # D++(N_A - 1) <= D: return D
    prev = torch.cat([d.unsqueeze(-1), dpp[..., :-1]], dim=-1)
    valid = dpp > prev
    if sigma is not None:
        broken = sigma < threshold
        valid = valid & (broken.cumsum(-1) == 0)  # the loop stops at the first break
    has = valid.any(-1) & ~early
    first = valid.to(torch.int8).argmax(-1)  # index of the first improving n
    reward = torch.where(has, dpp.gather(-1, first.unsqueeze(-1)).squeeze(-1), d)
    partners = torch.where(has, first + 1, torch.zeros_like(first))
    return Shaped(reward, partners, d, dpp)
