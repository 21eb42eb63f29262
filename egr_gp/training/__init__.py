"""The training layer: REINFORCE over batched rollouts, configured through Hydra.

* :mod:`~egr_gp.training.config`: the Hydra schema (:class:`~egr_gp.training.config.Config`)
  and its range checks; importing it registers the schemas;
* :mod:`~egr_gp.training.trainer`: the loop (:class:`~egr_gp.training.trainer.Trainer`);
* :mod:`~egr_gp.training.policies`: one Gaussian MLP policy per rover, stacked;
* :mod:`~egr_gp.training.checkpoint`, :mod:`~egr_gp.training.outputs`,
  :mod:`~egr_gp.training.metrics`: what a run writes and the names of its metrics;
* :mod:`~egr_gp.training.analysis`: posterior maps of the GP reward models;
* :mod:`~egr_gp.training.cli`: ``egr-train``.
"""
