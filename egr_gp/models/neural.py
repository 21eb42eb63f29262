"""The paper's neural-network baseline: an MLP per agent trained online towards the broadcast G.

Each ``observe`` takes ``steps_per_observe`` Adam steps on the squared error of minibatches of the
new observations, which is eq. 3's ``G_hat <- (1 - alpha) G_hat + alpha G`` in gradient form (the
learning rate plays alpha). The A agents' networks are one stacked ensemble (weights
``[A, in, out]``, one batched matmul per layer). Mean only: ``predict`` returns std = 0.

Shapes: A agents, S observations, Q queries, D features, H hidden units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn

from egr_gp.models.base import (
    RewardModel,
    check_generator_state,
    check_module_state,
    check_state_count,
    check_state_finite,
)


@dataclass
class NeuralConfig:
    """Configuration of :class:`NeuralRewardModel`: ``reward.neural`` of the ``nn`` reward (its
    seed is the constructor's ``seed``, the run's)."""

    hidden: int = 32
    layers: int = 2
    lr: float = 1e-3
    steps_per_observe: int = 4
    batch_size: int = 256


FLOAT32_MAX = float(torch.finfo(torch.float32).max) ** 0.5  # squared errors must stay finite


class StackedMLP(nn.Module):
    """A independent MLPs ``D -> H -> ... -> 1`` with tanh, evaluated with one bmm per layer.

    Args:
        n_agents: A; sizes: layer widths ``[D, H, ..., 1]``.
    """

    def __init__(
        self,
        n_agents: int,
        sizes: list[int],
        generator: torch.Generator,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__()
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1 / math.sqrt(fan_in)
            draw = torch.rand(n_agents, fan_in, fan_out, generator=generator, device="cpu")
            self.weights.append(nn.Parameter(((draw * 2 - 1) * bound).to(device)))
            self.biases.append(nn.Parameter(torch.zeros(n_agents, 1, fan_out, device=device)))

    def forward(self, x: Tensor) -> Tensor:
        """x: ``[A, S, D]`` -> ``[A, S]``."""
        h = x
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = torch.tanh(h)
        return h.squeeze(-1)


class NeuralRewardModel(RewardModel):
    """The neural approximation baseline (mean only; see the module docstring)."""

    kind = "neural"
    state_keys = ("net", "optimizer", "generator", "n_seen")
    has_uncertainty = False

    def __init__(
        self,
        n_agents: int,
        dim: int,
        config: NeuralConfig | None = None,
        *,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__(n_agents, dim, device, seed=seed)
        self.config = cfg = config or NeuralConfig()
        if cfg.hidden < 1 or cfg.layers < 1 or cfg.batch_size < 1 or cfg.steps_per_observe < 0:
            raise ValueError(
                "model.hidden, model.layers, model.batch_size must be >= 1, steps >= 0"
            )
        if not cfg.lr > 0:
            raise ValueError(f"model.lr must be > 0, got {cfg.lr!r}")
        # initial weights from a host generator (the same network on every device); the
        # minibatch draws continue its stream on the CPU, or use one of the model's device
        init = torch.Generator(device="cpu").manual_seed(seed)
        sizes = [dim] + [cfg.hidden] * cfg.layers + [1]
        self.net = StackedMLP(n_agents, sizes, init, self.device)
        self.generator = (
            init
            if self.device.type == "cpu"
            else torch.Generator(device=self.device).manual_seed(seed + 1)
        )
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)

    def observe(self, x: Tensor, y: Tensor) -> None:
        x, y = self._check_xy(x, y)
        n = x.shape[1]
        if n == 0:
            return
        if bool((y.abs() > FLOAT32_MAX).any()):
            raise ValueError(
                f"y holds values beyond the neural baseline's float32 range (|y| <= "
                f"{FLOAT32_MAX:.3g}, the square root of float32's 3.4e+38: it trains in float32 "
                f"on squared errors), got max |y| = {float(y.abs().max()):.3g}"
            )
        x, y = x.float(), y.float()
        for _ in range(self.config.steps_per_observe):
            size = (min(self.config.batch_size, n),)
            idx = torch.randint(0, n, size, generator=self.generator, device=self.device)
            loss = (self.net(x[:, idx]) - y[:, idx]).square().mean(-1).sum()
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
        self.n_seen += n

    def fit(self) -> None:
        """Nothing to refit: the network learns online in ``observe``."""

    def state_dict(self) -> dict:
        return {
            "net": self.net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "n_seen": self.n_seen,
        }

    def check_state_dict(self, state: dict) -> None:
        """Raise a ValueError naming what differs when ``state`` is not a neural baseline's of
        this agent count, feature dim and network size (another kind's, a crafted one)."""
        self._check_state(state)
        net = state["net"]
        if isinstance(net, dict) and "weights.0" in net:
            self._check_state_tensor("net weights.0", net["weights.0"], ("A", "D", None))
        check_module_state("net", net, self.net)
        self._check_optimizer_state(state["optimizer"])
        check_generator_state("generator", state["generator"], self.generator)
        check_state_count("n_seen", state["n_seen"])

    def _check_optimizer_state(self, given: Any) -> None:
        """Refuse an Adam state whose moments do not have the network's parameter shapes, or
        that holds NaN, inf, a negative step or a negative second moment."""
        ours = self.optimizer.state_dict()
        if not isinstance(given, dict) or not isinstance(given.get("state"), dict):
            raise ValueError(
                "state_dict optimizer must be an Adam state_dict (a dict with 'state')"
            )
        groups = given.get("param_groups")
        ids = [g["params"] for g in ours["param_groups"]]
        if (
            not isinstance(groups, list)
            or [g.get("params") if isinstance(g, dict) else g for g in groups] != ids
        ):
            raise ValueError(
                "state_dict optimizer's param_groups are not this network's (another network size)"
            )
        check_state_finite("optimizer", given)
        flat = [i for group in ids for i in group]
        shapes = dict(zip(flat, (p.shape for p in self.net.parameters()), strict=True))
        for i, moments in given["state"].items():
            where = f"state_dict optimizer['state'][{i!r}]"
            if i not in shapes or not isinstance(moments, dict):
                raise ValueError(f"{where} is no parameter's of this network")
            for key in ("exp_avg", "exp_avg_sq"):
                t = moments.get(key)
                if not isinstance(t, Tensor) or t.shape != shapes[i]:
                    got = tuple(t.shape) if isinstance(t, Tensor) else type(t).__name__
                    raise ValueError(
                        f"{where}[{key!r}] must have the parameter's shape {tuple(shapes[i])}, "
                        f"got {got}"
                    )
            if bool((moments["exp_avg_sq"] < 0).any()):
                raise ValueError(f"{where}['exp_avg_sq'] must be >= 0")
            step = moments.get("step")
            if not isinstance(step, (Tensor, int, float)) or bool(
                (torch.as_tensor(step) < 0).any()
            ):
                raise ValueError(f"{where}['step'] must be a number >= 0, got {step!r}")

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`'s output; a ValueError (nothing changed) if it does not fit
        this model (:meth:`check_state_dict`)."""
        self.check_state_dict(state)
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.n_seen = int(state["n_seen"])

    def posterior_block(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Mean ``[b, A, q]`` (differentiable in ``x``) and a zero covariance ``[b, A, q, q]``."""
        b, a, q, d = x.shape
        mean = self.net(x.to(torch.float32).permute(1, 0, 2, 3).reshape(a, b * q, d))
        mean = mean.reshape(a, b, q).transpose(0, 1).to(x.dtype)
        return mean, mean.new_zeros(b, a, q, q)

    @torch.no_grad()
    def predict(self, x: Tensor) -> tuple[Tensor, Tensor]:
        x = self._check_x(x).float()
        mean = self.net(x)
        return mean, torch.zeros_like(mean)
