"""One run from Python: compose a configuration as ``egr-train`` would, and train it.

::

    from egr_gp.training import compose_config, train

    config = compose_config(["experiment=demo", "method=egr_exact"])  # validated Config
    rows = train(["experiment=demo", "trainer.iterations=20"], "runs/demo")  # metrics rows

Both compose the shipped configuration (``egr_gp.conf``) with ``overrides`` (``egr-train``'s
command-line syntax), after the directories of ``config_dirs`` (``egr-train --config-dir``: their
options come first, so a file there may add an experiment or a method). Kinds registered from
Python before the call (models, layouts, feature maps, reward rules, methods) are selectable by
name: the registries are stored in Hydra's ConfigStore first
(:func:`~egr_gp.training.config.register_schemas`). :func:`train` goes through the checks,
locks, resume plan and outputs of ``egr-train`` (:func:`egr_gp.training.launch.run`), without
Hydra's ``.hydra/`` files and job log.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from egr_gp.training.config import Config, register_schemas, validate_config
from egr_gp.training.launch import run
from egr_gp.training.schemas import load_plugins


def compose(overrides: Sequence[str] = (), config_dirs: Sequence[str | Path] = ()) -> DictConfig:
    """The composed (unvalidated) DictConfig of ``egr-train <overrides>``.

    Args:
        overrides: ``key=value`` and ``group=option`` items, e.g. ``["method=egr_exact"]``.
        config_dirs: extra configuration directories, searched before the shipped one.

    Raises:
        hydra.errors.HydraException: an unknown group option or key, a wrong type (Hydra's
            own message).
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    load_plugins()
    register_schemas()
    items = list(overrides)
    if config_dirs:
        dirs = ",".join(f"file://{Path(d).resolve()}" for d in config_dirs)
        items = [f"hydra.searchpath=[{dirs}]", *items]
    if GlobalHydra.instance().is_initialized():  # e.g. inside another compose or a Hydra app
        GlobalHydra.instance().clear()
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        return hydra_compose("config", overrides=items)


def compose_config(overrides: Sequence[str] = (), config_dirs: Sequence[str | Path] = ()) -> Config:
    """The validated :class:`~egr_gp.training.config.Config` that ``egr-train <overrides>``
    would run (arguments as in :func:`compose`; a bad value raises a ValueError naming the
    field, as ``egr-train`` prints it)."""
    config = OmegaConf.to_object(compose(overrides, config_dirs))
    validate_config(config)
    return config


def train(
    overrides: Sequence[str] = (),
    run_dir: str | Path = "outputs/run",
    config_dirs: Sequence[str | Path] = (),
) -> list[dict]:
    """Train ``egr-train <overrides>`` into ``run_dir`` and return the metric rows.

    The run directory is locked, checked and written as ``egr-train hydra.run.dir=<run_dir>``
    does (``config.yaml``, ``overrides.yaml``, ``metrics.csv``, checkpoints, the evaluation);
    ``resume=true`` or ``resume=auto`` among the overrides continues a run there.

    Args:
        overrides: as in :func:`compose`.
        run_dir: the run directory (created; refused if it holds another run).
        config_dirs: as in :func:`compose`.

    Returns:
        One dict per iteration (``metrics.csv``'s columns; of the first seed with
        ``trainer.seed_batch`` > 1).

    Raises:
        ValueError: a bad config value, or a run directory that must not be used
            (:class:`~egr_gp.training.launch.RunError`).
    """
    cfg = compose(overrides, config_dirs)
    return run(cfg, Path(run_dir), list(overrides))
