"""The batched tightly coupled rover domain: B independent worlds stepping at once.

Every tensor is batch first. ``reset`` and ``step`` are plain tensor programs with no Python loop
over worlds, rovers or POIs; the rover-target distances computed for the sensors are reused for
the system reward. Conventions are those of docs/domain.md (see
:mod:`egr_gp.domain.rewards` and :mod:`egr_gp.domain.sensors`).

Shapes: B worlds, N rovers, P POIs, T steps per episode.
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import torch
from torch import Tensor

from egr_gp.domain import checks, layouts, rewards, sensors
from egr_gp.domain.layouts import Layout


@dataclass
class RoverEnvConfig:
    """Configuration of the rover domain (also the Hydra ``env`` schema).

    Attributes:
        n_rovers: N, rovers per world.
        world_width, world_height: the world is ``[0, W] x [0, H]``.
        episode_length: T, moves per episode.
        max_step: an action ``(dx, dy)`` is clipped to ``[-1, 1]`` per axis, then scaled by this.
        min_dist: distances are clamped below at this in the score and the sensors.
        score: ``"mean_closest"`` (paper eq. 7) or ``"closest_sq"`` (the lab's 2018 domain).
        include_start: whether the start positions count toward the episode objective.
        sensor_density: ``"inverse"`` (1/d, the paper) or ``"inverse_sq"`` (1/d^2).
        sensor_frame: ``"world"`` (world-aligned quadrants) or ``"heading"`` (quadrants relative
            to each rover's last direction of motion; initial heading +x).
        shared_layout: one layout for all B worlds (B rollouts of one task) or one per world.
        redraw_layout: draw a new layout at every ``reset()``; by default the layout is drawn at
            the first reset (or at a reset with a seed) and kept, as in the paper's experiments.
        layout: a layout config from :mod:`egr_gp.domain.layouts` (uniform, concentric or
            file), or a mapping whose ``kind`` selects one; by default the uniform layout. Under
            Hydra each kind is the typed schema of an ``env/layout`` group option.
    """

    n_rovers: int = 10
    world_width: float = 30.0
    world_height: float = 30.0
    episode_length: int = 50
    max_step: float = 1.0
    min_dist: float = 1.0
    score: str = "mean_closest"
    include_start: bool = False
    sensor_density: str = "inverse"
    sensor_frame: str = "world"
    shared_layout: bool = True
    redraw_layout: bool = False
    # Any: one of the layout configs (the kinds share no base class, so OmegaConf must not fix
    # the type here; the env/layout group option gives the node its schema)
    layout: Any = field(default_factory=layouts.UniformLayoutConfig)


# above this many (world, POI) rows the CPU step sorts only the observed POIs' distances
SPARSE_ROWS = 256


class StepResult(NamedTuple):
    """What :meth:`RoverEnv.step` returns.

    Attributes:
        obs: ``[B, N, 8]`` sensor values after the move.
        reward: ``[B]`` system reward ``G(z_t)`` of the new joint state.
        objective: ``[B]`` running episode objective ``sum_k max_{tau <= t} s_k``.
        done: ``[B]`` bool, True once ``episode_length`` moves are made.
    """

    obs: Tensor
    reward: Tensor
    objective: Tensor
    done: Tensor


class RoverEnv:
    """B independent rover worlds, optionally in G groups of B / G (one per training seed).

    State after :meth:`reset` (all batch first):
        positions ``[B, N, 2]``, pois ``[B, P, 2]``, values ``[B, P]``, radius ``[B, P]``,
        coupling ``[B, P]`` (long), t (the step counter, shared by all worlds), best_scores
        ``[B, P]`` (running best score of each POI), heading ``[B, N]`` and trajectory
        ``[B, T+1, N, 2]`` (index 0 the start positions).

    Groups (``groups=G``): worlds ``g * B/G .. (g+1) * B/G - 1`` form group g, which has its own
    layout generator, seeded by ``reset(seed=[s_0, .., s_{G-1}])``; group g's worlds are exactly
    those of an environment of ``B / G`` worlds reset with ``seed=s_g`` (the seed axis of the
    trainer batches seeds this way).

    Example:
        >>> env = RoverEnv(batch_size=64)
        >>> obs = env.reset(seed=0)                     # [64, 10, 8]
        >>> out = env.step(torch.zeros(64, 10, 2))      # out.reward: [64]
    """

    def __init__(
        self,
        config: RoverEnvConfig | None = None,
        *,
        batch_size: int = 1,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
        groups: int = 1,
        **overrides: Any,
    ) -> None:
        config = config if config is not None else RoverEnvConfig()
        if overrides:
            config = dataclasses.replace(config, **overrides)
        config = dataclasses.replace(config, layout=layouts.layout_config(config.layout))
        validate_env_config(config)
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        if isinstance(groups, bool) or not isinstance(groups, int) or groups < 1:
            raise ValueError(f"groups must be an integer >= 1, got {groups!r}")
        if batch_size % groups:
            raise ValueError(f"batch_size ({batch_size}) must be a multiple of groups ({groups})")
        self.config = config
        self.batch_size = batch_size
        self.n_rovers = config.n_rovers
        self.dtype = dtype
        self.device = torch.device(device)
        # layouts are drawn on the host (same seed, same world on every device), then moved
        self.groups = groups
        self.generators = [torch.Generator(device="cpu") for _ in range(groups)]
        self.layout: Layout | None = None
        self.t = 0
        self._hi = torch.tensor(
            [config.world_width, config.world_height], dtype=dtype, device=device
        )
        self._lo = torch.zeros(2, dtype=dtype, device=device)
        # StepResult.done, [B], for "not yet" and "done" (made once, not every step)
        self._done = torch.zeros(2, batch_size, dtype=torch.bool, device=device)
        self._done[1] = True
        # settings the step reads, as plain attributes (cheaper than config lookups)
        self._steps, self._max_step = config.episode_length, config.max_step
        self._min_dist, self._density = config.min_dist, config.sensor_density
        self._heading_frame = config.sensor_frame == "heading"
        self._mean_closest = config.score == "mean_closest"
        self._zero = torch.zeros((), dtype=dtype, device=device)
        self._cpu = self.device.type == "cpu"  # where a host check costs nothing

    @property
    def generator(self) -> torch.Generator:
        """The layout generator (of the first group)."""
        return self.generators[0]

    # -- episode --------------------------------------------------------------------------------

    @torch.no_grad()
    def reset(self, seed: int | None = None) -> Tensor:
        """Start a new episode in every world.

        Args:
            seed: seeds the environment's generator and draws the layout anew from it (same seed,
                same world); with groups, one seed per group. Without a seed the current layout
                is kept (unless ``redraw_layout``), and a never-seeded environment seeds itself
                from the OS.

        Returns:
            ``[B, N, 8]`` observations at the start positions.
        """
        cfg = self.config
        if seed is not None:
            seeds = [seed] if isinstance(seed, numbers.Integral) else list(seed)
            if len(seeds) != self.groups:
                raise ValueError(f"seed must be one seed per group ({self.groups}), got {seed!r}")
            for gen, s in zip(self.generators, seeds, strict=True):
                gen.manual_seed(int(s))
        elif self.layout is None:
            for gen in self.generators:
                gen.seed()
        if seed is not None or self.layout is None or cfg.redraw_layout:
            draws = [
                layouts.draw_layout(
                    cfg.layout,
                    batch_size=self.batch_size // self.groups,
                    n_rovers=cfg.n_rovers,
                    world=(cfg.world_width, cfg.world_height),
                    generator=gen,
                    shared=cfg.shared_layout,
                    dtype=self.dtype,
                    device=self.device,
                )
                for gen in self.generators  # a loop over seeds, once per layout draw
            ]
            self._set_layout(draws[0] if self.groups == 1 else layouts.concatenate(draws))
        b, n, steps = self.batch_size, cfg.n_rovers, cfg.episode_length
        self.t = 0
        self.trajectory = torch.zeros(b, steps + 1, n, 2, dtype=self.dtype, device=self.device)
        self.trajectory[:, 0] = self.layout.rover_start
        self.positions = self.trajectory[:, 0]
        self.heading = torch.zeros(b, n, dtype=self.dtype, device=self.device)
        obs, scores = self._observe()
        self.best_scores = scores.clone() if cfg.include_start else torch.zeros_like(scores)
        return obs

    def step(self, actions: Tensor) -> StepResult:
        """Move every rover of every world by its action.

        Args:
            actions: ``[B, N, 2]`` ``(dx, dy)``; clipped per axis to ``[-1, 1]`` (so +-inf are
                the extremes) and scaled by ``max_step``; the new positions are clamped to the
                world. A NaN action is an error, raised at the episode's last step (or by
                :meth:`check_finite_actions`): it makes the trajectory NaN from that step on.

        Returns:
            :class:`StepResult` ``(obs [B, N, 8], reward [B], objective [B], done [B])``.
        """
        # The hot path: at small B its cost is the number of tensor operations and of Python
        # attribute lookups, so everything a step needs is precomputed in _set_layout / reset,
        # and nothing here waits for the device (no host sync).
        t = self.t + 1
        if t > self._steps:
            raise RuntimeError("the episode is over (done); call reset() before step()")
        if actions.shape != self.positions.shape:
            raise ValueError(
                f"actions must have shape [B, N, 2] = {tuple(self.positions.shape)}, "
                f"got {tuple(actions.shape)}"
            )
        if actions.requires_grad:
            actions = actions.detach()
        if actions.dtype != self.dtype:
            actions = actions.to(self.dtype)
        move = actions.clamp(-1.0, 1.0)
        if self._max_step != 1.0:
            move = move * self._max_step
        new = self.trajectory[:, t]
        torch.clamp(self.positions + move, self._lo, self._hi, out=new)
        if self._heading_frame:
            moved = new - self.positions
            turned = torch.atan2(moved[..., 1], moved[..., 0])
            self.heading = torch.where(moved.abs().sum(-1) > 0, turned, self.heading)
        self.positions, self.t = new, t
        obs, scores = self._observe()
        best = torch.maximum(self.best_scores, scores, out=self.best_scores)
        if t == self._steps:
            self.check_finite_actions()
            return StepResult(obs, scores.sum(-1), best.sum(-1), self._done[1])
        return StepResult(obs, scores.sum(-1), best.sum(-1), self._done[0])

    def check_finite_actions(self) -> None:
        """Raise a ValueError if an action of this episode so far was NaN (the environment
        checks this once per episode, at its last step, so that a step never waits for the
        device: a NaN action makes every later position NaN, so the trajectory tells)."""
        if not checks.all_finite(self.trajectory[:, : self.t + 1]):
            raise ValueError(
                "actions must not be NaN: this episode received a NaN action (its positions are "
                "NaN from then on)"
            )

    # -- rewards of the current episode -----------------------------------------------------------

    @property
    def heading_frame(self) -> bool:
        return self._heading_frame

    def episode_objective(self) -> Tensor:
        """``[B]`` episode objective of the trajectory so far (``G_episode`` once done)."""
        return self.best_scores.sum(-1)

    @torch.no_grad()
    def difference_rewards(self) -> Tensor:
        """``[B, N]`` episode difference rewards of the trajectory so far (needs t >= 1)."""
        return rewards.difference_rewards(
            self._trajectory_so_far(), *self._poi_args(), **self._kw()
        )

    @torch.no_grad()
    def dpp_rewards(self, max_partners: int | None = None) -> Tensor:
        """``[B, N, n]`` episode D++, ``n = 1 .. max_partners`` (default N - 1, at least 1)."""
        n = max_partners if max_partners is not None else max(self.n_rovers - 1, 1)
        return rewards.dpp_rewards(self._trajectory_so_far(), *self._poi_args(), n, **self._kw())

    # -- internals --------------------------------------------------------------------------------

    def _set_layout(self, layout: Layout) -> None:
        cfg = self.config
        self.layout = layout
        self.pois, self.values = layout.pois, layout.values
        self.radius, self.coupling = layout.radius, layout.coupling
        n, p = cfg.n_rovers, layout.n_pois
        # Constants of the hot path, computed once per layout.
        self._weights = sensors.target_weights(self.values, n)  # [B, N, P+N]
        self._offsets = sensors.channel_offsets(p, n, self.device)  # [P+N]
        self._lut = sensors.QUADRANT_LUT.to(self.device)
        observable = self.coupling <= n
        self._kth = (self.coupling.clamp(max=n) - 1).unsqueeze(-1)  # [B, P, 1]
        # A POI needing more rovers than exist can never be observed: a radius of -inf fails
        # the test, so the hot path needs no padding.
        self._radius_eff = torch.where(observable, self.radius, float("-inf")).to(self.dtype)
        self._numer = self.values * self.coupling.to(self.dtype)  # V c, as V / mean = V c / sum
        # row selection pays off only on the CPU with many (world, POI) rows (measured)
        self._sparse_scores = self.device.type == "cpu" and self.batch_size * p > SPARSE_ROWS
        self._radius_row = self._radius_eff.unsqueeze(-2)  # [B, 1, P]
        self._n_pois = p
        # few worlds: the sensors' op-lean layout (sensors.sense), which takes these weights
        small = self.batch_size * n * 2 <= sensors.SMALL_STEP
        self._sign_weights = sensors.SIGN_WEIGHTS.to(self.dtype).to(self.device) if small else None
        shape = torch.Size((self.batch_size, n, p + n))
        self._buffers = None if small else sensors.SenseBuffers(shape, self.dtype, self.device)
        # the c closest of each POI: a partial sort to the largest coupling that can be met
        max_c = layout.max_coupling
        if max_c is None:
            max_c = int(layout.coupling.max()) if p else 1
        self._closest = max(min(max_c, n), 1)

    def _observe(self) -> tuple[Tensor, Tensor]:
        """Sensors ``[B, N, 8]`` and POI scores ``[B, P]`` at the current positions."""
        targets = torch.cat([self.pois, self.positions], dim=-2)  # [B, P + N, 2]
        obs, dist = sensors.sense(
            self.positions,
            targets,
            self._weights,
            self._offsets,
            self._min_dist,
            self._density,
            self.heading if self._heading_frame else None,
            lut=self._lut,
            sign_weights=self._sign_weights,
            buffers=self._buffers,
        )
        return obs, self._scores(dist[..., : self._n_pois])  # [B, N, P]

    def _scores(self, d: Tensor) -> Tensor:
        """POI scores from the rover-POI distances ``[B, N, P]`` (the sensors' layout); the same
        result as :func:`rewards.poi_scores`.

        A POI is observed iff at least ``c`` rovers are strictly inside its radius, which a count
        decides without sorting. On the CPU with many worlds, rewards are sparse (most POIs
        unobserved at most steps), so only the observed POIs' distance lists are gathered and
        sorted. With few worlds, or on an accelerator (where selecting rows would sync with the
        host), every list is partially sorted and the unobserved ones masked: fewer tensor
        operations, no sync.
        """
        min_dist = self._min_dist
        observed = (d < self._radius_row).sum(-2) >= self.coupling  # [B, P]
        if not self._sparse_scores:
            if self._cpu and not bool(observed.any()):  # most steps observe nothing
                return torch.zeros_like(observed, dtype=d.dtype)
            d = d.transpose(-1, -2)  # [B, P, N]
            if self._mean_closest:
                closest = torch.topk(d, self._closest, dim=-1, largest=False).values
                closest = closest.clamp_(min=min_dist).cumsum(-1)
                value = self._numer / closest.gather(-1, self._kth).squeeze(-1)  # kth < k
            else:
                value = self.values / d.amin(-1).clamp_(min=min_dist).square()
            return torch.where(observed, value, self._zero)
        scores = torch.zeros(observed.shape, dtype=d.dtype, device=d.device)
        rows = observed.view(-1).nonzero().squeeze(-1)
        if rows.numel() == 0:
            return scores
        # the observed (world, POI) pairs' distance lists [R, N], without transposing all of d
        d_obs = d[rows // self._n_pois, :, rows % self._n_pois]
        if self._mean_closest:
            closest = torch.sort(d_obs, dim=-1).values.clamp_(min=min_dist)
            sums = closest.cumsum(-1).gather(-1, self._kth.view(-1, 1).index_select(0, rows))
            value = self._numer.reshape(-1).index_select(0, rows) / sums.squeeze(-1)
        else:
            nearest = d_obs.amin(-1).clamp_(min=min_dist)
            value = self.values.reshape(-1).index_select(0, rows) / nearest.square()
        return scores.view(-1).index_copy_(0, rows, value).view(observed.shape)

    def _trajectory_so_far(self) -> Tensor:
        return self.trajectory[:, : self.t + 1]

    def _poi_args(self) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        return self.pois, self.values, self.radius, self.coupling

    def _kw(self) -> dict[str, Any]:
        cfg = self.config
        return {"min_dist": cfg.min_dist, "score": cfg.score, "include_start": cfg.include_start}


def validate_env_config(cfg: RoverEnvConfig) -> None:
    """Raise a ValueError naming the first field of the config that is out of range."""
    _int_at_least(cfg.n_rovers, "env.n_rovers", 1)
    _int_at_least(cfg.episode_length, "env.episode_length", 1)
    for name in ("world_width", "world_height", "max_step", "min_dist"):
        checks.check_positive(getattr(cfg, name), f"env.{name}")
    if cfg.score not in checks.SCORES:
        raise ValueError(f"env.score must be one of {checks.SCORES}, got {cfg.score!r}")
    if cfg.sensor_density not in sensors.DENSITIES:
        raise ValueError(
            f"env.sensor_density must be one of {sensors.DENSITIES}, got {cfg.sensor_density!r}"
        )
    if cfg.sensor_frame not in sensors.FRAMES:
        raise ValueError(
            f"env.sensor_frame must be one of {sensors.FRAMES}, got {cfg.sensor_frame!r}"
        )
    layouts.validate_layout_config(
        layouts.layout_config(cfg.layout),
        n_rovers=cfg.n_rovers,
        world=(cfg.world_width, cfg.world_height),
    )


def _int_at_least(x: Any, name: str, low: int) -> None:
    if isinstance(x, bool) or not isinstance(x, int) or x < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {x!r}")
