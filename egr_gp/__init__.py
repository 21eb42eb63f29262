"""egr-gp: Gaussian Processes as multiagent reward models (Dixit, Airiau, Tumer, AAMAS 2020).

Layers, each a package, imports running down only (see ARCHITECTURE.md):

* :mod:`egr_gp.domain`: the rover domain (env, layouts, sensors, rewards G / D / D++);
* :mod:`egr_gp.models`: reward models (exact and sparse GP, the additive team GP, the neural
  baseline);
* :mod:`egr_gp.shaping`: features, BoTorch acquisition, Algorithm 1, counterfactual sources and
  the table of reward rules;
* :mod:`egr_gp.training`: the REINFORCE trainer, its Hydra config, checkpoints and ``egr-train``;
* :mod:`egr_gp.report`: runs on disk, statistics, tables, figures, ``egr-report`` and windows of
  training.

The paper's reproduction (its profiles, claims, calibrated worlds and results) is the ``paper/``
folder of the repository, beside this package and not part of it.
"""

__version__ = "0.2.0"
