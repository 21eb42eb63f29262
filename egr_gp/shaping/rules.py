"""Reward rules: one table entry per reward kind, from counterfactuals to per-step rewards.

Every reward kind is a :class:`RewardRule` in :data:`REWARD_RULES`: which counterfactual source
it reads (the functional form or a learned model), which counterfactuals it needs, which model
(if any), which timings it supports, and the function that shapes the rewards:

============  ==========  ===========================================  =====================
kind          source      shaped reward                                model
============  ==========  ===========================================  =====================
``g``         true        ``G(z)`` broadcast to every rover            -
``d``         true        ``G(z) - G(z_{-i})`` (eq. 1)                 -
``dpp``       true        Algorithm 1 on the true counterfactuals      -
``nn``        model       Algorithm 1 on the model's mean (eq. 4)      the neural baseline
``egr``       model       Algorithm 1 with optimism (eqs. 11-13)       the ``model`` group's GP
============  ==========  ===========================================  =====================

A new reward kind is one more entry; the trainer, the config checks and the report read this
table and never compare reward names.

Shapes: B worlds, T steps, N rovers, K partners.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from torch import Tensor

from egr_gp.shaping.counterfactuals import TIMINGS, Counterfactuals
from egr_gp.shaping.stepping_stones import algorithm1


class Shaped(NamedTuple):
    """What a rule returns.

    Attributes:
        reward: ``[B, T, N]`` float32 per-step rewards.
        partners: ``[B, T, N]`` long, Algorithm 1's n (0: the difference reward was returned),
            or None for rules without stepping stones.
        stats: per-iteration metrics of the rule.
    """

    reward: Tensor
    partners: Tensor | None
    stats: dict[str, float]


Shaper = Callable[[Counterfactuals, int, float], Shaped]


def broadcast_g(cf: Counterfactuals, n_rovers: int, threshold: float) -> Shaped:
    """Every rover gets the system reward: ``[B, T]`` -> ``[B, T, N]``."""
    b, steps = cf.g.shape
    return Shaped(cf.g.unsqueeze(-1).expand(b, steps, n_rovers), None, {})


def difference(cf: Counterfactuals, n_rovers: int, threshold: float) -> Shaped:
    """``D_i = G(z) - G(z_{-i})`` per step (eq. 1; eq. 11 when ``G(z_{-i})`` is estimated)."""
    return Shaped((cf.g.unsqueeze(-1) - cf.g_minus).float(), None, {})


def stepping_stones(cf: Counterfactuals, n_rovers: int, threshold: float) -> Shaped:
    """Algorithm 1 on every rover-step; stats: the mean n chosen, and the mean std at z_{+n}."""
    b, steps, n, k = cf.g_plus.shape
    out = algorithm1(
        cf.g.reshape(-1),
        cf.g_minus.reshape(b * steps, n),
        cf.g_plus.reshape(b * steps, n, k),
        None if cf.std is None else cf.std.reshape(b * steps, n, k),
        threshold,
        check=cf.estimated,  # the functional form is never NaN (and a check syncs a device)
    )
    stats = {"partners_mean": float(out.partners.float().mean())}
    if cf.std is not None:
        stats["posterior_std_mean"] = float(cf.std.mean())
    return Shaped(out.reward.reshape(b, steps, n).float(), out.partners.reshape(b, steps, n), stats)


@dataclass(frozen=True)
class RewardRule:
    """How one reward kind is computed.

    Attributes:
        source: ``true`` (the functional form) or ``model`` (a learned reward model).
        minus, plus: whether the rule needs ``G(z_{-i})`` and ``G(z_{+n})``.
        shape: ``(counterfactuals, n_rovers, threshold) ->`` :class:`Shaped`.
        model: for model sources, ``neural`` (``reward.neural``) or ``gp`` (the ``model``
            group: exact or sparse).
        timings: the ``reward.timing`` values it supports.
    """

    source: str
    minus: bool
    plus: bool
    shape: Shaper
    model: str | None = None
    timings: tuple[str, ...] = TIMINGS

    @property
    def uses_gp(self) -> bool:
        return self.model == "gp"


# Learned models model the instantaneous G(z_t): only the functional form has increments.
_MODEL_TIMINGS = ("instantaneous",)

REWARD_RULES: dict[str, RewardRule] = {
    "g": RewardRule("true", minus=False, plus=False, shape=broadcast_g),
    "d": RewardRule("true", minus=True, plus=False, shape=difference),
    "dpp": RewardRule("true", minus=True, plus=True, shape=stepping_stones),
    "nn": RewardRule("model", True, True, stepping_stones, model="neural", timings=_MODEL_TIMINGS),
    "egr": RewardRule("model", True, True, stepping_stones, model="gp", timings=_MODEL_TIMINGS),
}
REWARD_KINDS = tuple(REWARD_RULES)
