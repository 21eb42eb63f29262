"""Posterior maps: what a rover's reward model believes about the world, position by position.

For the paper's claim that optimism comes from the posterior std (sec. 5), the useful picture is
the std (and mean) of rover ``i``'s model at every point of the world when the rover stands there
alone with ``n = 0 .. n_max`` imagined partners (``z_{+n}`` of eq. 12). The other rovers are
taken out of the picture (moved far outside the world), so the map shows the rover's own
coordinate and partner axes and not where its teammates happen to be. A feature map reads the
rovers around a rover and not its index, so every rover alone at a point has the same state
there: the maps are every agent's model at one set of states. Maps that read the POIs
(``poi_relative``) read the env's first world's.

The team model (:class:`~egr_gp.models.team.TeamGPRewardModel`, one ``f`` shared by every
rover) has one map, ``A = 1``: ``f``'s posterior mean and std at the rover's local state with
``n`` partners (``predict_f``; the team's estimate of that rover and its ``n`` copies alone is
``(n + 1) f``, whose mean and std are these times ``n + 1``).

Shapes: A = N agents, R grid points per axis (``resolution``), K partners, D features.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from egr_gp.domain.env import RoverEnv
from egr_gp.domain.sensors import rover_sensors
from egr_gp.models.team import TeamGPRewardModel
from egr_gp.shaping.features import FeatureConfig, PoiSites, counterfactual_features

# where absent rovers stand: far enough that 1/d sensor densities vanish and no count sees them
_FAR = -1.0e4


@dataclass
class PosteriorMaps:
    """Posterior over a grid of positions.

    Attributes:
        xs: ``[R]`` grid x coordinates; ys: ``[R]`` grid y coordinates.
        mean, std: ``[A, n_max + 1, R, R]`` (agent, imagined partners, y index, x index);
            ``A = 1`` for the team model (its ``f``).
    """

    xs: Tensor
    ys: Tensor
    mean: Tensor
    std: Tensor


@torch.no_grad()
def posterior_maps(
    model,
    env: RoverEnv,
    features: FeatureConfig,
    max_partners: int,
    n_max: int,
    resolution: int = 31,
) -> PosteriorMaps:
    """Every agent's posterior mean and std at each grid point with 0 .. ``n_max`` partners.

    Args:
        model: a :class:`~egr_gp.models.base.RewardModel` over ``features``, or the team model
            (one group: a seed's).
        env: an env with the run's config (its layout gives the POI sensor readings and the
            POIs of ``poi_relative``).
        features: the model's feature map.
        max_partners: K, what the model's features were built with (the trainer's), which fixes
            the count normalisation of ``position_count``.
        n_max: the largest number of imagined partners drawn (<= ``max_partners``).
        resolution: R, grid points per axis.
    """
    if not 0 <= n_max <= max_partners:
        raise ValueError(f"n_max must be in [0, {max_partners}], got {n_max!r}")
    if resolution < 2:
        raise ValueError(f"resolution must be >= 2, got {resolution!r}")
    cfg = env.config
    n = cfg.n_rovers
    dev = env.pois.device
    xs = torch.linspace(0.0, cfg.world_width, resolution, device=dev)
    ys = torch.linspace(0.0, cfg.world_height, resolution, device=dev)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    grid = torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=-1)  # [R * R, 2]
    g = grid.shape[0]
    # world p: rover 0 at grid point p, every other rover far away; it serves every agent (see
    # the module docstring), where N worlds per point would cost N^2 rovers' sensors
    positions = torch.full((g, n, 2), _FAR, device=dev)
    positions[:, 0] = grid
    # heading-frame sensors are read with heading 0
    obs = rover_sensors(
        positions, env.pois[:1], env.values[:1], min_dist=cfg.min_dist, density=cfg.sensor_density
    )
    x, _, x_plus = counterfactual_features(
        features,
        positions,
        obs,
        max_partners,
        world=(cfg.world_width, cfg.world_height),
        min_dist=cfg.min_dist,
        layout=PoiSites(env.pois[:1], env.radius[:1], env.coupling[:1]),
    )
    own = torch.cat([x[:, 0].unsqueeze(1), x_plus[:, 0, :n_max]], dim=1)  # [R * R, n_max + 1, D]
    queries = own.unsqueeze(0).expand(n, *own.shape)  # [A, R * R, n_max + 1, D]
    if isinstance(model, TeamGPRewardModel):  # one f for every rover: rover 0's states
        if model.n_groups != 1:
            raise ValueError(f"the team model must have one group (a seed's), got {model.n_groups}")
        n = 1
        mean, std = model.predict_f(queries[:1].reshape(1, g * (n_max + 1), -1).double())
    else:
        mean, std = model.predict(queries.reshape(n, g * (n_max + 1), -1).double().contiguous())
    shape = (n, resolution, resolution, n_max + 1)
    mean = mean.reshape(shape).permute(0, 3, 1, 2).float()
    std = std.reshape(shape).permute(0, 3, 1, 2).float()
    return PosteriorMaps(xs, ys, mean, std)
