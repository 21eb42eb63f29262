"""REINFORCE's arithmetic, as pure functions of tensors: discounted returns, the per-step
per-rover baseline and normalisation (each seed's own), and each seed's loss.

Shapes: B worlds (S seed groups of b, seed-major), T steps, N rovers per seed.
"""

from __future__ import annotations

import torch
from torch import Tensor


def discounted_returns(rewards: Tensor, gamma: float) -> Tensor:
    """``R_t = r_t + gamma * R_{t+1}`` of ``rewards [B, T, N]``; returns ``[B, T, N]``."""
    returns = rewards.new_zeros(rewards.shape)
    running = rewards.new_zeros(rewards[:, 0].shape)
    for step in range(rewards.shape[1] - 1, -1, -1):  # a loop over time, not over rovers
        running = rewards[:, step] + gamma * running
        returns[:, step] = running
    return returns


def advantages(rewards: Tensor, gamma: float, worlds: list[slice], normalize: bool) -> Tensor:
    """Discounted returns of ``rewards [B, T, N]`` minus the per-step, per-rover mean over each
    seed's worlds (``worlds``: one slice of B per seed), each seed's optionally divided by its own
    std; returns ``[B, T, N]``."""
    returns = discounted_returns(rewards, gamma)
    parts = []
    for seed_worlds in worlds:  # the baseline and the normalisation are each seed's own
        seed_returns = returns[seed_worlds]
        adv = seed_returns - seed_returns.mean(0, keepdim=True)
        if normalize:
            adv = adv / (adv.std() + 1e-8)
        parts.append(adv)
    return parts[0] if len(parts) == 1 else torch.cat(parts)


def seed_losses(
    log_prob: Tensor,
    entropy: Tensor,
    advantages: Tensor,
    worlds: list[slice],
    agents: list[slice],
    entropy_coef: float,
) -> list[Tensor]:
    """Each seed's REINFORCE loss: ``-mean(log_prob * advantages)`` over its worlds, steps and
    rovers, minus ``entropy_coef`` times its policies' mean entropy. ``log_prob`` and
    ``advantages`` are ``[B, T, N]``, ``entropy`` ``[S * N]`` (one per stacked policy)."""
    weighted = log_prob * advantages
    if len(worlds) == 1:
        return [-weighted.mean() - entropy_coef * entropy.mean()]
    return [
        -weighted[w].mean() - entropy_coef * entropy[a].mean()
        for w, a in zip(worlds, agents, strict=True)
    ]
