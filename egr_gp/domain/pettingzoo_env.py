"""A PettingZoo ``ParallelEnv`` view of one rover world, for use from other multi-agent libraries.

Agents are ``rover_0 .. rover_{N-1}``; observations are the 8 sensor values (``Box(0, inf, (8,))``,
float32), actions ``(dx, dy)`` in ``Box(-1, 1, (2,))`` (a NaN or infinite action is refused at its
step, naming the agent). Every agent receives the same team reward, chosen by ``reward``:

* ``"global"`` (default): the system reward ``G(z_t)`` of the new joint state;
* ``"increment"``: the increase of the running episode objective, which sums to ``G_episode``.

Episodes end by truncation after ``episode_length`` moves (there is no terminal state). This wraps
:class:`egr_gp.domain.env.RoverEnv` with ``batch_size=1``; training code should use the batched
environment directly. ``render_mode="rgb_array"`` makes :meth:`RoverParallelEnv.render` return the
world and the trajectory so far as an ``[H, W, 3]`` uint8 array (drawn by
:func:`egr_gp.domain.plotting.world_rgb_array`).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from egr_gp.domain.env import RoverEnv, RoverEnvConfig

REWARD_KINDS = ("global", "increment")


class RoverParallelEnv(ParallelEnv):
    """One rover world as a PettingZoo parallel environment.

    Args:
        config: the domain configuration (:class:`RoverEnvConfig`); overrides as keywords.
        reward: ``"global"`` or ``"increment"`` (see the module docstring).
    """

    metadata = {"name": "egr_gp_rovers_v0", "render_modes": ["rgb_array"]}

    def __init__(
        self,
        config: RoverEnvConfig | None = None,
        *,
        reward: str = "global",
        render_mode: str | None = None,
        **overrides: Any,
    ):
        if reward not in REWARD_KINDS:
            raise ValueError(f"reward must be one of {REWARD_KINDS}, got {reward!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.env = RoverEnv(config, batch_size=1, **overrides)
        self.reward_kind = reward
        self.possible_agents = [f"rover_{i}" for i in range(self.env.n_rovers)]
        self.agents: list[str] = []
        self.render_mode = render_mode
        self._objective = 0.0

    @functools.cache  # noqa: B019 - one space object per agent, as the API asks
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(low=0.0, high=np.inf, shape=(8,), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(low=-1.0, high=1.0, shape=(2,), dtype=np.float32)

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs = self.env.reset(seed=seed)
        self.agents = list(self.possible_agents)
        self._objective = 0.0
        return self._obs_dict(obs), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("the episode is over; call reset() before step()")
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise ValueError(f"actions for unknown or finished agents: {sorted(unknown)}")
        joint = np.zeros((1, self.env.n_rovers, 2), dtype=np.float32)
        for i, agent in enumerate(self.possible_agents):
            if agent in actions:  # a missing agent stands still
                joint[0, i] = self._action(agent, actions[agent])
        out = self.env.step(torch.from_numpy(joint))
        objective = float(out.objective[0])
        team = float(out.reward[0]) if self.reward_kind == "global" else objective - self._objective
        self._objective = objective
        done = bool(out.done[0])
        obs = self._obs_dict(out.obs)
        agents = self.agents
        rewards = {a: team for a in agents}
        terminations = {a: False for a in agents}
        truncations = {a: done for a in agents}
        infos = {a: {"objective": objective} for a in agents}
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    @staticmethod
    def _action(agent: str, action: Any) -> np.ndarray:
        """One agent's action as a finite float32 ``[2]``, checked at the step it is given (the
        batched environment checks only at the episode's end, after NaN has spread)."""
        try:
            with np.errstate(over="ignore"):  # beyond float32: inf, refused below
                arr = np.asarray(action, dtype=np.float32)
        except (TypeError, ValueError):
            raise ValueError(
                f"action of {agent} must be 2 numbers (dx, dy), got {action!r}"
            ) from None
        if arr.size != 2:
            raise ValueError(f"action of {agent} must be 2 numbers (dx, dy), got shape {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(
                f"action of {agent} must be finite (no NaN or inf, |a| <= 3.4e38 in float32), "
                f"got {np.asarray(action).reshape(-1).tolist()}"
            )
        return arr.reshape(2)

    def state(self) -> np.ndarray:
        """Global state: the rover positions, flattened ``[2 N]``."""
        return self.env.positions[0].reshape(-1).numpy().copy()

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """The world, its POIs and the rovers' trajectory so far as an ``[H, W, 3]`` uint8 array
        (``render_mode`` or ``mode`` ``"rgb_array"``); None without a render mode."""
        mode = mode or self.render_mode
        if mode is None:
            return None
        if mode != "rgb_array":
            raise ValueError(f"render mode must be 'rgb_array', got {mode!r}")
        from egr_gp.domain.plotting import world_rgb_array

        env, cfg = self.env, self.env.config
        if env.layout is None:
            raise RuntimeError("call reset() before render()")
        return world_rgb_array(
            env.pois[0],
            env.values[0],
            env.radius[0],
            env.coupling[0],
            env.trajectory[0, : env.t + 1],
            world=(cfg.world_width, cfg.world_height),
            title=f"t = {env.t}, G_episode = {float(env.episode_objective()[0]):.3f}",
        )

    def close(self) -> None:
        pass

    def _obs_dict(self, obs: torch.Tensor) -> dict[str, np.ndarray]:
        arr = obs[0].numpy().astype(np.float32, copy=True)
        return {agent: arr[i] for i, agent in enumerate(self.possible_agents)}
