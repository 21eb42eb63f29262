"""The registries in Hydra's ConfigStore, and methods registered from Python.

The registries below the training layer are plain dicts (models:
:data:`~egr_gp.models.REWARD_MODELS`, :data:`~egr_gp.models.TEAM_MODELS`; layouts:
:data:`~egr_gp.domain.layouts.LAYOUTS`); :func:`sync_schemas` stores each entry's config
dataclass as the option of its group, so that a kind registered from a user's module is
selected by name with no YAML file:

* ``schema``: the run's :class:`~egr_gp.training.config.Config` (``env.layout`` left to its group);
* ``model/<kind>``: each registered model's config (``model=exact``, ``model=my_gp``);
* ``env/layout/<kind>``: each registered layout's config (``env/layout=concentric``);
* ``method/<name>``: each method of :func:`register_method` (``method=my_method``).

A YAML option of the same name in a config directory would shadow the stored one (the search
path lists the files first), so a registered kind has no YAML of its own name.
:func:`egr_gp.training.config.register_schemas` calls :func:`sync_schemas`; every compose
(``egr-train``, :func:`egr_gp.training.api.compose`) runs it first.

A method is a reward kind, the model it reads (or none) and optionally a feature map and other
settings: what ``conf/method/<name>.yaml`` says for the shipped ones.

Registrations run where their module is imported: in the user's script before
:func:`~egr_gp.training.api.train`, or, for ``egr-train``, in a module an installed package names
as an ``egr_gp.plugins`` entry point (:func:`load_plugins`).
"""

from __future__ import annotations

import copy
import importlib.resources
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

from egr_gp.domain.layouts import LAYOUTS, add_layout_dir
from egr_gp.models import REWARD_MODELS, TEAM_MODELS, model_kinds
from egr_gp.shaping.features import feature_kinds
from egr_gp.shaping.rules import REWARD_RULES

# name -> the method's node (a `# @package _global_` config)
METHODS: dict[str, dict[str, Any]] = {}


def register_method(
    name: str,
    *,
    reward: str,
    model: str | None = None,
    features: str | None = None,
    settings: dict[str, Any] | None = None,
    replace: bool = False,
) -> dict[str, Any]:
    """Register ``method=<name>``: a reward kind with the model it reads.

    Args:
        name: the option's name.
        reward: a registered reward kind (``reward.kind``, :data:`~egr_gp.shaping.REWARD_RULES`).
        model: a registered model kind (``model=<kind>``), or None for the rules that read no
            model (the method then clears ``model``, as ``method=dpp`` does).
        features: a registered feature map kind (``reward.features.kind``), or None for the
            default.
        settings: any other fields, nested as in the config (e.g.
            ``{"reward": {"alpha": 2.0}, "model": {"fit_every": 5}}``).
        replace: replace an earlier registration of ``name``.

    Returns:
        The method's node (stored in Hydra's ConfigStore at the next :func:`sync_schemas`).
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"a method name must be a name such as 'my_method', got {name!r}")
    if name in METHODS and not replace:
        raise ValueError(f"method {name!r} is already registered; pass replace=True")
    if reward not in REWARD_RULES:
        raise ValueError(
            f"method {name!r}: reward must be one of {tuple(REWARD_RULES)}, got {reward!r}"
        )
    if model is not None and model not in model_kinds():
        raise ValueError(f"method {name!r}: model must be one of {model_kinds()}, got {model!r}")
    if features is not None and features not in feature_kinds():
        raise ValueError(
            f"method {name!r}: features must be one of {feature_kinds()}, got {features!r}"
        )
    node: dict[str, Any] = copy.deepcopy(settings or {})
    section = node.setdefault("reward", {})
    section["kind"] = reward
    if features is not None:
        section.setdefault("features", {})["kind"] = features
    if model is None:
        node["model"] = None
    else:
        node["defaults"] = [{"override /model": model}, "_self_"]
    METHODS[name] = node
    return node


PLUGIN_GROUP = "egr_gp.plugins"
_LOADED: set[str] = set()


def load_plugins() -> list[str]:
    """Import every module an installed package names under the entry-point group
    ``egr_gp.plugins`` (its registrations run on import), once per process; returns the
    names loaded now. A package declares one in its ``pyproject.toml``::

        [project.entry-points."egr_gp.plugins"]
        my_models = "my_package.egr_models"
    """
    from importlib.metadata import entry_points

    loaded = []
    for ep in entry_points(group=PLUGIN_GROUP):
        if ep.name not in _LOADED:
            _LOADED.add(ep.name)
            ep.load()
            loaded.append(ep.name)
    return loaded


def shipped_conf_dir() -> Path:
    """The configuration folder ``egr-train`` composes from (the package ``egr_gp.conf``)."""
    return Path(str(importlib.resources.files("egr_gp.conf")))


def sync_schemas(config_cls: type) -> None:
    """Store ``config_cls`` as ``schema`` and every registered model, layout and method as
    the option of its group (see the module docstring); idempotent, so call it before every
    compose. Relative layout paths are also looked up in the shipped configuration folder."""
    add_layout_dir(shipped_conf_dir())
    cs = ConfigStore.instance()
    schema = OmegaConf.structured(config_cls)
    # the model and layout groups give these nodes their own typed schema (merging one model's
    # or layout's schema into another's would fail: they are different dataclasses); no model
    # unless a method names one
    schema.model = None
    schema.env.layout = MISSING
    cs.store(name="schema", node=schema)
    for kind, spec in {**REWARD_MODELS, **TEAM_MODELS}.items():
        cs.store(group="model", name=kind, node=spec.config)
    for kind, spec in LAYOUTS.items():
        cs.store(group="env/layout", name=kind, node=spec.config)
    for name, node in METHODS.items():
        cs.store(group="method", name=name, node=copy.deepcopy(node), package="_global_")
