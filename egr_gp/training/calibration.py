"""Calibrating a world before a method runs on it: how often the untrained policies already
observe a POI, and how the functional form's methods end after training.

``experiment=uniform_tight`` must pose the paper's problem: its criteria (written into the
experiment's config and REPRODUCTION.md before any EGR run on it) are that the untrained policy
observes at most 0.05 POIs per episode (mean over B = 256 episodes; :func:`untrained_observations`)
and that after training D++ with the functional form ends at least 1.5x D and 1.5x G (10 seeds;
the report's calibration claims).

Shapes: B episodes, P POIs.
"""

from __future__ import annotations

import dataclasses
import tempfile

from egr_gp.training.config import Config

# the criteria of a world that poses the paper's problem
MAX_UNTRAINED_POIS = 0.05
CALIBRATION_BATCH = 256
MIN_DPP_OVER_D_AND_G = 1.5


def untrained_observations(cfg: Config, batch_size: int = CALIBRATION_BATCH) -> float:
    """Mean number of POIs observed per episode by the untrained policies of ``cfg`` (its seed
    draws the world and the policies, as iteration 0 of a run), over ``batch_size`` episodes."""
    from egr_gp.training.trainer import Trainer

    trainer_cfg = dataclasses.replace(cfg.trainer, batch_size=batch_size, posterior_maps=[])
    reward = dataclasses.replace(cfg.reward, kind="g", timing="instantaneous")
    run = dataclasses.replace(cfg, trainer=trainer_cfg, reward=reward)
    with tempfile.TemporaryDirectory(prefix="egr-calibration-") as out:
        batch = Trainer(run, out).rollout()
    return float((batch.poi_best > 0).sum(-1).float().mean())
