"""REINFORCE's arithmetic against a slow loop written out by hand."""

from __future__ import annotations

import torch

from egr_gp.training import reinforce


def _returns_by_hand(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    b, t, n = rewards.shape
    out = torch.zeros(b, t, n, dtype=torch.float64)
    for w in range(b):
        for i in range(n):
            for s in range(t):
                out[w, s, i] = sum(gamma ** (u - s) * float(rewards[w, u, i]) for u in range(s, t))
    return out


def test_discounted_returns_equal_the_sum_written_out():
    rewards = torch.randn(3, 6, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    got = reinforce.discounted_returns(rewards, 0.9)
    torch.testing.assert_close(got, _returns_by_hand(rewards, 0.9))


def test_each_seeds_advantages_are_its_own_run_alone():
    """Two seeds of 4 worlds: each seed's baseline and std are its own, so its advantages equal
    those of its worlds computed alone; the baseline leaves every step's mean at 0."""
    g = torch.Generator().manual_seed(1)
    rewards = torch.randn(8, 5, 3, generator=g, dtype=torch.float64)
    worlds = [slice(0, 4), slice(4, 8)]
    both = reinforce.advantages(rewards, 0.95, worlds, normalize=True)
    for w in worlds:
        alone = reinforce.advantages(rewards[w], 0.95, [slice(0, 4)], normalize=True)
        torch.testing.assert_close(both[w], alone)
        returns = _returns_by_hand(rewards[w], 0.95)
        centred = returns - returns.mean(0, keepdim=True)
        torch.testing.assert_close(alone, centred / (centred.std() + 1e-8))
    plain = reinforce.advantages(rewards, 0.95, [slice(0, 8)], normalize=False)
    torch.testing.assert_close(plain.mean(0), torch.zeros(5, 3, dtype=torch.float64))


def test_seed_losses_weigh_each_seeds_worlds_and_entropy():
    g = torch.Generator().manual_seed(2)
    log_prob, adv = torch.randn(4, 3, 2, generator=g), torch.randn(4, 3, 2, generator=g)
    entropy = torch.rand(4, generator=g)  # 2 seeds x 2 rovers
    worlds, agents = [slice(0, 2), slice(2, 4)], [slice(0, 2), slice(2, 4)]
    losses = reinforce.seed_losses(log_prob, entropy, adv, worlds, agents, 0.1)
    for k, (w, a) in enumerate(zip(worlds, agents, strict=True)):
        by_hand = -(log_prob[w] * adv[w]).sum() / log_prob[w].numel() - 0.1 * entropy[a].mean()
        torch.testing.assert_close(losses[k], by_hand)
    (one,) = reinforce.seed_losses(log_prob, entropy, adv, [slice(0, 4)], [slice(0, 4)], 0.0)
    torch.testing.assert_close(one, -(log_prob * adv).mean())
