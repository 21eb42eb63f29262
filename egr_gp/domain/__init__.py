"""The domain layer: the tightly coupled rover domain, with no learning in it.

* :mod:`~egr_gp.domain.rewards`: G, episode G, D and D++ as pure, checked functions;
  :mod:`~egr_gp.domain.scoring` holds their closed-form kernels (sorted distances);
* :mod:`~egr_gp.domain.sensors`: the 8 quadrant sensors (eqs. 5, 6);
* :mod:`~egr_gp.domain.layouts`: uniform, concentric and file layouts;
* :mod:`~egr_gp.domain.env`: :class:`~egr_gp.domain.env.RoverEnv`, B worlds stepping at once;
* :mod:`~egr_gp.domain.pettingzoo_env`: a PettingZoo ``ParallelEnv`` view of one world;
* :mod:`~egr_gp.domain.plotting`: pictures of worlds and trajectories;
* :mod:`~egr_gp.domain.checks`: the argument checks; :mod:`~egr_gp.domain.demo`: ``egr-demo``.

Imports run down the layers only: domain <- models <- shaping <- training <- report.
"""
