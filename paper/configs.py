"""The paper's Hydra configs (``paper/conf``: its calibrated worlds, variants and earlier
selections) on top of the toolkit's (``egr_gp.conf``).

Every paper command composes through :func:`compose`, and every ``egr-train`` it starts gets
:data:`SEARCHPATH`, so ``experiment=uniform_tight`` or ``variant=eq4`` resolve the same way
from any working directory. By hand: ``egr-train --config-dir paper/conf experiment=uniform_tight``.
"""

from __future__ import annotations

from pathlib import Path

PAPER_CONF = Path(__file__).resolve().parent / "conf"
# a Hydra override (not a task override: it is not written into a run's overrides.yaml)
SEARCHPATH = f"hydra.searchpath=[file://{PAPER_CONF}]"


def compose(overrides: list[str]):
    """``(cfg, config)``: the DictConfig and the validated Config that ``egr-train overrides``
    would run with the paper's configs on the search path."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module
    from omegaconf import OmegaConf

    from egr_gp.training.config import validate_config

    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        cfg = hydra_compose("config", overrides=[SEARCHPATH, *overrides])
    config = OmegaConf.to_object(cfg)
    validate_config(config)
    return cfg, config
