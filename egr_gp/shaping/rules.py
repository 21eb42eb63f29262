"""Reward rules: one table entry per reward kind, from counterfactuals to per-step rewards.

Every reward kind is a :class:`RewardRule` registered in :data:`REWARD_RULES`
(:func:`register_reward_rule`): which counterfactual source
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
``egr_team``  team        Algorithm 1 with optimism, counterfactuals   ``model=team``: one
                          from one additive team GP (fitted            additive GP of G over
                          centrally, used by every rover)              the joint state
``d_team``    team        ``G(z) - G_hat(z_{-i})`` anchored (eq. 1     ``model=team``
                          with the team GP's counterfactual), no
                          stepping stones
============  ==========  ===========================================  =====================

A new reward kind is one more :func:`register_reward_rule` call (from any module); the trainer,
the config checks and the report read this table and never compare reward names.
:func:`check_reward_model` (run by the config checks) gives each rule the ``model`` group option
its ``model`` names.

Shapes: B worlds, T steps, N rovers, K partners.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

from torch import Tensor

from egr_gp.models import REWARD_MODELS, TEAM_MODELS, model_kinds
from egr_gp.shaping.counterfactuals import TIMINGS, Counterfactuals
from egr_gp.shaping.features import feature_map_class, team_feature_kinds
from egr_gp.shaping.needed_queries import PLUS_QUERIES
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
    partners = out.partners.reshape(b, steps, n)
    shaped = Shaped(out.reward.reshape(b, steps, n).float(), partners, {})
    return shaped._replace(stats=shaped_stats(shaped, cf))


def shaped_stats(shaped: Shaped, cf: Counterfactuals) -> dict[str, float]:
    """A rule's metrics of (a group of worlds of) its output: the mean n Algorithm 1 chose and
    the mean std at ``z_{+n}``; none for rules without stepping stones."""
    if shaped.partners is None:
        return {}
    stats = {"partners_mean": float(shaped.partners.float().mean())}
    if cf.std is not None:  # over the rover-steps whose z_{+n} were estimated
        std = cf.std if cf.plus_at is None else cf.std[cf.plus_at]
        stats["posterior_std_mean"] = float(std.mean()) if std.numel() else math.nan
    return stats


@dataclass(frozen=True)
class RewardRule:
    """How one reward kind is computed.

    Attributes:
        source: ``true`` (the functional form), ``model`` (a learned reward model per rover,
            :class:`~egr_gp.shaping.model_counterfactuals.ModelCounterfactuals`) or ``team``
            (one team model, :class:`~egr_gp.shaping.team_counterfactuals.TeamCounterfactuals`).
        minus, plus: whether the rule needs ``G(z_{-i})`` and ``G(z_{+n})``.
        shape: ``(counterfactuals, n_rovers, threshold) ->`` :class:`Shaped`.
        model: for model sources, ``neural`` (``reward.neural``) or ``gp`` (the ``model``
            group: a per-rover model of ``egr_gp.models.REWARD_MODELS``); for team sources
            ``team`` (a team model of ``egr_gp.models.TEAM_MODELS``, ``model=team``).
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

REWARD_RULES: dict[str, RewardRule] = {}
# the sources a rule may read (the trainer builds each) and the models each source takes
RULE_MODELS = {"true": (None,), "model": ("neural", "gp"), "team": ("team",)}


def register_reward_rule(kind: str, rule: RewardRule, *, replace: bool = False) -> RewardRule:
    """Register ``rule`` as ``reward.kind=<kind>`` (select it with a method:
    ``egr_gp.training.register_method(name, reward=kind, ...)``).

    Args:
        kind: the reward kind's name.
        rule: its :class:`RewardRule`: a source of :data:`RULE_MODELS` with one of the models
            that source takes, and the timings it supports (of ``TIMINGS``).
        replace: replace an earlier registration of ``kind``.

    Returns:
        ``rule``.
    """
    if not isinstance(kind, str) or not kind.isidentifier():
        raise ValueError(f"a reward kind must be a name such as 'my_rule', got {kind!r}")
    if not isinstance(rule, RewardRule):
        raise TypeError(f"rule of reward kind {kind!r} must be a RewardRule, got {rule!r}")
    if kind in REWARD_RULES and not replace:
        raise ValueError(f"reward kind {kind!r} is already registered; pass replace=True")
    if rule.source not in RULE_MODELS or rule.model not in RULE_MODELS[rule.source]:
        raise ValueError(
            f"reward kind {kind!r}: source {rule.source!r} with model {rule.model!r}; a rule reads "
            f"one of the sources and models {RULE_MODELS}"
        )
    if not rule.timings or any(t not in TIMINGS for t in rule.timings):
        raise ValueError(f"reward kind {kind!r}: timings must be some of {TIMINGS}")
    if rule.source != "true" and rule.timings != _MODEL_TIMINGS:
        raise ValueError(
            f"reward kind {kind!r}: a learned source models the instantaneous G(z): timings "
            f"must be {_MODEL_TIMINGS}"
        )
    REWARD_RULES[kind] = rule
    return rule


register_reward_rule("g", RewardRule("true", minus=False, plus=False, shape=broadcast_g))
register_reward_rule("d", RewardRule("true", minus=True, plus=False, shape=difference))
register_reward_rule("dpp", RewardRule("true", minus=True, plus=True, shape=stepping_stones))
register_reward_rule(
    "nn", RewardRule("model", True, True, stepping_stones, model="neural", timings=_MODEL_TIMINGS)
)
register_reward_rule(
    "egr", RewardRule("model", True, True, stepping_stones, model="gp", timings=_MODEL_TIMINGS)
)
register_reward_rule(
    "egr_team",
    RewardRule("team", True, True, stepping_stones, model="team", timings=_MODEL_TIMINGS),
)
# D with the team GP's G_hat(z_{-i}) as the counterfactual (anchored: G(z) - (G_hat(z) -
# G_hat(z_{-i}))), no stepping stones: the team model's credit without its partner side
register_reward_rule(
    "d_team", RewardRule("team", True, False, difference, model="team", timings=_MODEL_TIMINGS)
)


def _check_plus_queries(reward: Any, rule: RewardRule, diagnostics: bool) -> None:
    """``reward.plus_queries``: ``stones`` and ``all`` for every learned source (the team GP
    skips the rover-steps without stepping stones under ``stones``; a per-rover model estimates
    them all either way), ``needed`` (only what Algorithm 1 reads,
    :mod:`~egr_gp.shaping.needed_queries`) for every learned source without the diagnostics,
    which compare every estimate."""
    value, kind = getattr(reward, "plus_queries", "stones"), reward.kind
    if value not in PLUS_QUERIES:
        raise ValueError(
            f"reward.plus_queries must be one of {'|'.join(PLUS_QUERIES)}, got {value!r}"
        )
    if value != "needed":
        return
    if rule.source not in ("model", "team"):
        learned = "|".join(k for k, x in REWARD_RULES.items() if x.source in ("model", "team"))
        raise ValueError(
            f"reward.plus_queries=needed is read only by the learned models "
            f"(reward.kind={learned}), not by reward.kind={kind} (the functional form computes "
            "every z_{+n} exactly)"
        )
    if diagnostics:
        raise ValueError(
            "reward.plus_queries=needed leaves the z_{+n} that Algorithm 1 does not read "
            "unestimated, and trainer.diagnostics=true compares every one with the functional "
            "form at every iteration: use reward.plus_queries=stones with the diagnostics, "
            "trainer.diagnostics_every > 1 (every z_{+n} queried at those iterations only), or "
            "trainer.diagnostics_plus=queried (the queried z_{+n} scored, no query more)"
        )


def check_reward_model(reward: Any, model: Any, *, diagnostics: bool = False) -> None:
    """Raise a ValueError naming the field where the ``model`` group does not fit the reward:
    a team model (:data:`~egr_gp.models.TEAM_MODELS`, ``model=team``) exactly for the rules
    whose model is ``team`` (with features that give team states), a per-rover model
    (:data:`~egr_gp.models.REWARD_MODELS`, ``model=exact|sparse|<registered>``) for ``gp``
    rules, no model needed by the others; the per-rover and the team forms of eq. 4
    (``reward.estimated_g``, ``reward.anchored``) only where they are read.

    Args:
        reward: the reward config (``kind``, ``features.kind``, ``estimated_g``, ``anchored``;
            :class:`~egr_gp.training.config.RewardConfig`).
        model: the ``model`` group's config (a registered model's config), or None (no model:
            the rules of the functional form and the neural baseline, whose network is
            ``reward.neural``).
        diagnostics: ``trainer.diagnostics`` asking every ``z_{+n}`` at every iteration
            (``trainer.diagnostics_every`` 1 and ``trainer.diagnostics_plus=every``).
    """
    rule, kind = REWARD_RULES[reward.kind], reward.kind
    team = rule.model == "team"
    team_kinds = "|".join(k for k, x in REWARD_RULES.items() if x.model == "team")
    if model is None:
        if team or rule.uses_gp:
            need = (
                f"model={'|'.join(TEAM_MODELS)} (a team model)"
                if team
                else f"a GP per rover (model={'|'.join(REWARD_MODELS)})"
            )
            raise ValueError(
                f"reward.kind={kind} needs {need}, got no model (model=null): choose a method "
                "that names a model, or set model=<kind>"
            )
    else:
        spec = REWARD_MODELS.get(getattr(model, "kind", None)) or TEAM_MODELS.get(
            getattr(model, "kind", None)
        )
        if spec is None or type(model) is not spec.config:
            raise ValueError(
                f"model must be the config of one of the registered models "
                f"{sorted(model_kinds())} (model={'|'.join(model_kinds())}), got "
                f"{type(model).__name__}"
            )
        spec.validate(model)
        if team and not spec.team:
            raise ValueError(
                f"reward.kind={kind} needs model={'|'.join(TEAM_MODELS)} (a team model: one "
                f"model of G over the joint state), got model.kind={model.kind!r}"
            )
        if rule.uses_gp and spec.team:
            raise ValueError(
                f"reward.kind={kind} needs a GP per rover, model={'|'.join(REWARD_MODELS)}, got "
                f"model.kind={model.kind!r} (the team GP of reward.kind={team_kinds})"
            )
    if team and not feature_map_class(reward.features.kind).has_team_states:
        raise ValueError(
            f"reward.features.kind must be one of {team_feature_kinds()} for reward.kind={kind} "
            f"(maps that give team states), got {reward.features.kind!r}"
        )
    if team and reward.estimated_g:
        raise ValueError(
            f"reward.estimated_g=true is eq. 4 of the per-rover models; reward.kind={kind}'s "
            "form of it is reward.anchored (default true)"
        )
    _check_plus_queries(reward, rule, diagnostics)
    if not team and not reward.anchored:
        raise ValueError(
            f"reward.anchored=false is read only by reward.kind={team_kinds}, not by "
            f"reward.kind={kind}"
        )
