"""The training layer: REINFORCE over batched rollouts, configured through Hydra.

* :mod:`~egr_gp.training.api`: one run from Python, :func:`compose_config` and :func:`train`;
* :mod:`~egr_gp.training.config`: the Hydra schema (:class:`~egr_gp.training.config.Config`)
  and its range checks; importing it registers the schemas;
* :mod:`~egr_gp.training.schemas`: the registries (models, layouts, methods) in Hydra's
  ConfigStore, and :func:`register_method`;
* :mod:`~egr_gp.training.trainer`: the loop (:class:`~egr_gp.training.trainer.Trainer`);
* :mod:`~egr_gp.training.policies`: one Gaussian MLP policy per rover, stacked;
* :mod:`~egr_gp.training.checkpoint`, :mod:`~egr_gp.training.outputs`,
  :mod:`~egr_gp.training.metrics`: what a run writes and the names of its metrics;
* :mod:`~egr_gp.training.analysis`: posterior maps of the GP reward models;
* :mod:`~egr_gp.training.cli`: ``egr-train``.
"""

from egr_gp.training.api import compose, compose_config, train
from egr_gp.training.schemas import register_method

__all__ = ["compose", "compose_config", "register_method", "train"]
