"""The smallest run the training tests make (3 rovers, 4 steps, 3 POIs, 2 iterations of 2 worlds,
D++ on the functional form, no posterior maps) and the config ``egr-train`` would compose from
overrides; imported as ``from tiny import ...`` like ``tests/domain/reference.py``."""

from __future__ import annotations

from hydra import compose, initialize_config_module
from omegaconf import DictConfig

TINY = [
    "experiment=none",
    "env.n_rovers=3",
    "env.episode_length=4",
    "env.layout.n_pois=3",
    "trainer.iterations=2",
    "trainer.batch_size=2",
    "trainer.progress=false",
    "trainer.figures=false",
    "trainer.posterior_maps=[]",
    "method=dpp",
]


def compose_overrides(overrides) -> DictConfig:
    """The config of ``egr-train <overrides>`` (not yet validated)."""
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))
