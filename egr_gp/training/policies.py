"""One independent Gaussian policy per rover, held as one stacked ensemble.

Each rover's policy is an MLP from its 8 sensor values to the mean of ``(dx, dy)`` in ``[-1, 1]^2``
(tanh output), with a learnable per-rover log std. The N networks share no weights: they are
stacked (weights ``[N, in, out]``) and evaluated with one batched matmul per layer, not a Python
loop over rovers. Sensor densities are unbounded, so inputs pass through ``log1p`` first. The
environment clips the sampled actions; the log-probability is that of the unclipped sample.

Shapes: B worlds, N rovers.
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
        generator: torch.Generator | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__()
        sizes = [obs_dim] + [hidden] * layers + [act_dim]
        self.weights, self.biases = nn.ParameterList(), nn.ParameterList()
        # initial weights are drawn on the host (the same policies on every device), then moved
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1 / math.sqrt(fan_in)
            draw = torch.rand(n_agents, fan_in, fan_out, generator=generator, device="cpu")
            self.weights.append(nn.Parameter(((draw * 2 - 1) * bound).to(device)))
            self.biases.append(nn.Parameter(torch.zeros(n_agents, 1, fan_out, device=device)))
        self.log_std = nn.Parameter(
            torch.full((n_agents, act_dim), float(init_log_std), device=device)
        )

    def forward(self, obs: Tensor) -> Tensor:
        """Mean action. obs: ``[B, N, 8]`` -> ``[B, N, 2]`` in ``[-1, 1]``."""
        h = torch.log1p(obs).transpose(0, 1)  # [N, B, 8]: agent-major for bmm
        for w, b in zip(self.weights, self.biases, strict=True):
            h = torch.tanh(torch.baddbmm(b, h, w))  # hidden layers and the bounded output alike
        return h.transpose(0, 1)

    def sample(self, obs: Tensor, generator: torch.Generator) -> tuple[Tensor, Tensor, Tensor]:
        """Sample actions. Returns ``(actions [B, N, 2], log_prob [B, N], entropy [N])``."""
        mean = self(obs)
        std = self.log_std.exp()
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        actions = (mean + std * noise).detach()
        # log_prob of the detached sample under the current parameters (gradient flows via mean/std)
        log_prob = (
            -0.5 * ((actions - mean) / std).square() - self.log_std - 0.5 * math.log(2 * math.pi)
        ).sum(-1)
        entropy = (self.log_std + 0.5 * math.log(2 * math.pi * math.e)).sum(-1)
        return actions, log_prob, entropy
