"""egr-gp: Gaussian Processes as multiagent reward models (Dixit, Airiau, Tumer, AAMAS 2020).

Layers, each a package, imports running down only (see ARCHITECTURE.md):

* :mod:`egr_gp.domain`: the rover domain (env, layouts, sensors, rewards G / D / D++);
* :mod:`egr_gp.models`: reward models (exact and sparse GP, neural baseline);
* :mod:`egr_gp.shaping`: features, BoTorch acquisition, Algorithm 1, counterfactual sources and
  the table of reward rules;
* :mod:`egr_gp.training`: the REINFORCE trainer, its Hydra config, checkpoints and ``egr-train``;
* :mod:`egr_gp.report`: runs on disk, statistics, tables, figures, claims, ``egr-report`` and
  ``egr-reproduce``.

``egr_gp.rewards``, ``egr_gp.env`` and ``egr_gp.acquisition`` re-export their modules at the paths
users import.
"""

__version__ = "0.2.0"
