"""The reward-model registries: which model class and config dataclass a ``model=<kind>`` names.

Two registries, plain dicts filled by one call each (the shipped models register themselves in
their own modules; a user's model registers from the user's module):

* :data:`REWARD_MODELS`: per-rover models, :class:`~egr_gp.models.base.RewardModel`
  subclasses (one model per agent, batched), read by the model counterfactual source
  (``reward.kind=egr`` and every rule whose ``model`` is ``gp``);
  :func:`register_reward_model`.
* :data:`TEAM_MODELS`: team models, one model of G over the joint state with the interface of
  :class:`~egr_gp.models.team.TeamGPRewardModel` (not a RewardModel), read by the team
  counterfactual source (rules whose ``model`` is ``team``); :func:`register_team_model`.

A kind names one entry of one registry. The training layer stores each registered config
dataclass as the Hydra option ``model/<kind>`` (``egr_gp.training.config.register_schemas``),
so that a registered model is selected with ``model=<kind>`` and needs no YAML file.

Example::

    @dataclass
    class MyGPConfig:
        kind: str = "my_gp"
        lengthscale: float = 0.3

    class MyGP(RewardModel):
        ...                     # the constructor contract: RewardModel's docstring

    register_reward_model("my_gp", config=MyGPConfig, model=MyGP)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

from egr_gp.models.base import RewardModel


class ModelSpec(NamedTuple):
    """A registered model option.

    Attributes:
        kind: its name (``model=<kind>``, the config's ``kind`` field).
        config: the config dataclass (the Hydra schema of ``model=<kind>``).
        model: the class the trainer builds from it.
        validate: ``validate(config)`` raises a ValueError naming the first out-of-range
            ``model.<field>`` (run by the config checks before training).
        team: whether it is a team model (:data:`TEAM_MODELS`) or a per-rover one.
    """

    kind: str
    config: type
    model: type
    validate: Callable[[Any], None]
    team: bool = False


REWARD_MODELS: dict[str, ModelSpec] = {}
TEAM_MODELS: dict[str, ModelSpec] = {}


def _no_checks(config: Any) -> None:
    """The default ``validate``: the config's types are checked by OmegaConf."""


def _register(
    registry: dict[str, ModelSpec],
    kind: str,
    config: type,
    model: type,
    validate: Callable[[Any], None] | None,
    replace: bool,
) -> ModelSpec:
    if not isinstance(kind, str) or not kind.isidentifier():
        raise ValueError(f"a model kind must be a name such as 'my_gp', got {kind!r}")
    if not dataclasses.is_dataclass(config) or not isinstance(config, type):
        raise TypeError(f"config of model {kind!r} must be a dataclass, got {config!r}")
    defaults = {f.name: f.default for f in dataclasses.fields(config)}
    if defaults.get("kind") != kind:
        raise ValueError(
            f"config {config.__name__} of model {kind!r} needs a field `kind: str = {kind!r}` "
            f"(it names the option in a run's config), got {defaults.get('kind', 'none')!r}"
        )
    other = TEAM_MODELS if registry is REWARD_MODELS else REWARD_MODELS
    if kind in other or (kind in registry and not replace):
        raise ValueError(
            f"model kind {kind!r} is already registered (by {model_spec(kind).model.__name__}); "
            "pick another name, or pass replace=True to replace it in its own registry"
        )
    spec = ModelSpec(kind, config, model, validate or _no_checks, registry is TEAM_MODELS)
    registry[kind] = spec
    return spec


def register_reward_model(
    kind: str,
    *,
    config: type,
    model: type[RewardModel],
    validate: Callable[[Any], None] | None = None,
    replace: bool = False,
) -> ModelSpec:
    """Register a per-rover reward model as the option ``model=<kind>``.

    Args:
        kind: the option's name; ``config``'s ``kind`` field must default to it.
        config: a dataclass with a ``kind`` field and a default for every field.
        model: a :class:`~egr_gp.models.base.RewardModel` subclass, built by the trainer as
            ``model(n_agents, dim, config, seed=seed, device=device)`` (the contract:
            :class:`~egr_gp.models.base.RewardModel`).
        validate: range checks of ``config`` (a ValueError naming ``model.<field>``).
        replace: replace an earlier registration of ``kind``.

    Returns:
        The registered :class:`ModelSpec`.
    """
    if not (isinstance(model, type) and issubclass(model, RewardModel)):
        raise TypeError(
            f"model of kind {kind!r} must be a RewardModel subclass, got {model!r}; a model of G "
            "over the joint state registers with register_team_model"
        )
    return _register(REWARD_MODELS, kind, config, model, validate, replace)


def register_team_model(
    kind: str,
    *,
    config: type,
    model: type,
    validate: Callable[[Any], None] | None = None,
    replace: bool = False,
) -> ModelSpec:
    """Register a team model (one model of G over the joint state, built by the team source as
    ``model(n_groups, dim, config, seed=seed, seeds=[seed], device=device)`` with the interface of
    :class:`~egr_gp.models.team.TeamGPRewardModel`) as the option ``model=<kind>``, for the
    rules whose ``model`` is ``team``. Arguments as in :func:`register_reward_model`."""
    if not isinstance(model, type) or issubclass(model, RewardModel):
        raise TypeError(
            f"team model {kind!r} must be a class that is not a per-rover RewardModel "
            f"(register that with register_reward_model), got {model!r}"
        )
    return _register(TEAM_MODELS, kind, config, model, validate, replace)


def model_spec(kind: str) -> ModelSpec:
    """The registered option ``kind`` (per-rover or team), or a ValueError naming
    ``model.kind`` and the registered kinds."""
    spec = REWARD_MODELS.get(kind) or TEAM_MODELS.get(kind)
    if spec is None:
        raise ValueError(f"model.kind must be one of {model_kinds()}, got {kind!r}")
    return spec


def model_kinds() -> tuple[str, ...]:
    """Every registered model kind: the per-rover ones, then the team ones."""
    return (*REWARD_MODELS, *TEAM_MODELS)
