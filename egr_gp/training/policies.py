"""One independent Gaussian policy per rover, held as one stacked ensemble.

Each rover's policy is an MLP from its 8 sensor values to the mean of ``(dx, dy)`` in ``[-1, 1]^2``
(tanh output), with a learnable per-rover log std. The N networks share no weights: they are
stacked (weights ``[N, in, out]``) and evaluated with one batched matmul per layer, not a Python
loop over rovers. Sensor densities are unbounded, so inputs pass through ``log1p`` first. The
environment clips the sampled actions; the log-probability is that of the unclipped sample.

The seed axis: with ``groups=S`` the ensemble holds the policies of S independent runs (S x N
networks, group-major), drawn from one generator per group, and reads worlds in S groups of
B / S (the environment's groups); group s's policies, actions and log-probabilities are exactly
those of an ensemble of N built from group s's generator.

Shapes: B worlds (S groups of b = B / S), N rovers.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class PolicyEnsemble(nn.Module):
    """N independent policies ``8 -> hidden (x layers) -> 2``.

    Args:
        n_agents: N; hidden, layers: MLP width and depth; init_log_std: initial log std.
        generator: seeds the initial weights (a CPU generator).
        device: where the parameters live.
    """

    def __init__(
        self,
        n_agents: int,
        *,
        obs_dim: int = 8,
        act_dim: int = 2,
        hidden: int = 32,
        layers: int = 2,
        init_log_std: float = -0.5,
        generator: torch.Generator | list[torch.Generator] | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__()
        generators = generator if isinstance(generator, (list, tuple)) else [generator]
        self.n_agents, self.groups = n_agents, len(generators)
        sizes = [obs_dim] + [hidden] * layers + [act_dim]
        self.weights, self.biases = nn.ParameterList(), nn.ParameterList()
        # initial weights are drawn on the host (the same policies on every device), then moved;
        # each group draws layer by layer from its own generator, as a separate run does
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1 / math.sqrt(fan_in)
            draw = torch.cat(
                [
                    torch.rand(n_agents, fan_in, fan_out, generator=gen, device="cpu")
                    for gen in generators
                ]
            )
            self.weights.append(nn.Parameter(((draw * 2 - 1) * bound).to(device)))
            self.biases.append(
                nn.Parameter(torch.zeros(self.groups * n_agents, 1, fan_out, device=device))
            )
        self.log_std = nn.Parameter(
            torch.full((self.groups * n_agents, act_dim), float(init_log_std), device=device)
        )

    def forward(self, obs: Tensor) -> Tensor:
        """Mean action. obs: ``[B, N, 8]`` -> ``[B, N, 2]`` in ``[-1, 1]``."""
        h = self._agent_major(torch.log1p(obs))  # [S N, b, 8]: agent-major for bmm
        for w, b in zip(self.weights, self.biases, strict=True):
            h = torch.tanh(torch.baddbmm(b, h, w))  # hidden layers and the bounded output alike
        return self._world_major(h)

    def sample(
        self, obs: Tensor, generator: torch.Generator | list[torch.Generator]
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Sample actions (one generator per group). Returns ``(actions [B, N, 2], log_prob
        [B, N], entropy [S N])``."""
        mean = self(obs)
        generators = generator if isinstance(generator, (list, tuple)) else [generator]
        std, log_std = self.log_std.exp(), self.log_std
        if self.groups > 1:  # [S, b, N, 2] against [S, 1, N, 2]: each seed as a run alone
            # (log_std reaches the loss along the same three edges as with one seed, exp, the
            # log-density and the entropy, so its gradient is summed in the same order)
            mean = mean.unflatten(0, (self.groups, -1))
            std, log_std = (x.view(self.groups, 1, self.n_agents, -1) for x in (std, log_std))
        noise = torch.cat(
            [
                torch.randn(mean.shape[-3:], generator=g, dtype=mean.dtype, device=mean.device)
                for g in generators  # a loop over seeds: each draws the noise of its worlds
            ]
        ).view(mean.shape)
        actions = (mean + std * noise).detach()
        # log_prob of the detached sample under the current parameters (gradient flows via mean/std)
        log_prob = (
            -0.5 * ((actions - mean) / std).square() - log_std - 0.5 * math.log(2 * math.pi)
        ).sum(-1)
        entropy = (self.log_std + 0.5 * math.log(2 * math.pi * math.e)).sum(-1)
        if self.groups > 1:
            actions, log_prob = actions.flatten(0, 1), log_prob.flatten(0, 1)
        return actions, log_prob, entropy

    @torch.no_grad()
    def group(self, s: int) -> PolicyEnsemble:
        """Group ``s``'s N policies as an ensemble of their own (a copy)."""
        hidden = self.weights[0].shape[-1]
        one = PolicyEnsemble(
            self.n_agents,
            obs_dim=self.weights[0].shape[1],
            act_dim=self.log_std.shape[-1],
            hidden=hidden,
            layers=len(self.weights) - 1,
            generator=torch.Generator(device="cpu"),
            device=self.log_std.device,
        )
        agents = slice(s * self.n_agents, (s + 1) * self.n_agents)
        one.load_state_dict({k: v[agents] for k, v in self.state_dict().items()})
        return one

    def _agent_major(self, x: Tensor) -> Tensor:
        """``[S b, N, F]`` -> ``[S N, b, F]``."""
        if self.groups == 1:
            return x.transpose(0, 1)
        return x.unflatten(0, (self.groups, -1)).transpose(1, 2).flatten(0, 1)

    def _world_major(self, x: Tensor) -> Tensor:
        """``[S N, b, F]`` -> ``[S b, N, F]``."""
        if self.groups == 1:
            return x.transpose(0, 1)
        s, n = self.groups, self.n_agents
        return x.unflatten(0, (s, n)).transpose(1, 2).flatten(0, 1)
