"""Counterfactual sources: the functional form against egr_gp.domain.rewards and a plain loop,
and the model source on a scripted model and on a real GP."""

from __future__ import annotations

import pytest
import torch

from egr_gp.domain import rewards as R
from egr_gp.domain.env import RoverEnv
from egr_gp.models import ExactGPRewardModel
from egr_gp.models.base import RewardModel
from egr_gp.shaping import Rollout, ShapingConfig, TrueCounterfactuals, algorithm1, model_estimates
from egr_gp.shaping.features import FeatureConfig


class ScriptedModel(RewardModel):
    """Predicts mean and std as scripted functions of the count feature (position_count)."""

    def __init__(self, n_agents, mean_of_count, std_of_count):
        super().__init__(n_agents, 3)
        self.mean_of_count, self.std_of_count = mean_of_count, std_of_count

    def observe(self, x, y):
        pass

    def fit(self):
        pass

    def predict(self, x):
        k = x[..., 2]
        return self.mean_of_count(k), self.std_of_count(k)

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass


def test_algorithm1_through_the_model_path_on_a_scripted_model():
    env = RoverEnv(batch_size=2, n_rovers=4)
    obs = env.reset(seed=0)
    positions = torch.full((2, 4, 2), 15.0)  # all rovers together: count = 4 for each
    k_max = 4 + 3
    model = ScriptedModel(
        4, lambda k: (k * k_max >= 6.5).double() * 10.0, lambda k: torch.full_like(k, 0.1)
    )
    cfg = ShapingConfig(alpha=1.0, std_range=[0.0, 10.0])
    g_minus, g_plus, sigma = model_estimates(
        model, cfg, FeatureConfig(), positions, obs, world=(30.0, 30.0)
    )
    # counts: z_{-i} = 3 -> mean 0; z_{+n} = 4 + n -> mean 10 from n = 3 on (7 >= 6.5); + 0.1 std
    torch.testing.assert_close(g_minus, torch.zeros(2, 4, dtype=torch.float64))
    torch.testing.assert_close(
        g_plus, torch.tensor([0.1, 0.1, 10.1], dtype=torch.float64).expand(2, 4, 3)
    )
    out = algorithm1(torch.zeros(2, dtype=torch.float64), g_minus, g_plus, sigma)
    assert (out.partners == 1).all()  # D++(1) = 0.1 > D = 0
    out = algorithm1(torch.zeros(2, dtype=torch.float64), g_minus, g_plus, sigma, threshold=0.5)
    assert (out.partners == 0).all()  # std 0.1 < 0.5 breaks at n = 1


def test_functional_form_through_algorithm1_equals_rewards():
    env = RoverEnv(batch_size=16)
    env.reset(seed=1)
    gen = torch.Generator().manual_seed(0)
    for _ in range(20):
        env.step(2 * torch.rand(16, 10, 2, generator=gen) - 1)
    args = (env.positions, env.pois, env.values, env.radius, env.coupling)
    rollout = Rollout(env.trajectory[:, :21], torch.zeros(0), torch.zeros(0), env.layout)
    cf = TrueCounterfactuals(max_partners=9)(rollout)  # every step; the last is env.positions
    g, g_minus, g_plus = cf.g[:, -1], cf.g_minus[:, -1], cf.g_plus[:, -1]
    assert cf.std is None and cf.g_plus.shape == (16, 20, 10, 9)
    out = algorithm1(g, g_minus, g_plus)
    torch.testing.assert_close(out.d, R.step_difference_rewards(*args))
    torch.testing.assert_close(out.dpp, R.step_dpp_rewards(*args, 9))
    torch.testing.assert_close(g, R.system_reward(*args))
    # and Algorithm 1's choice, recomputed by a plain loop
    for b in range(16):
        for i in range(10):
            d, dpp = out.d[b, i].item(), out.dpp[b, i].tolist()
            expect = d
            if dpp[-1] > d:
                prev = d
                for n in range(1, 10):
                    if dpp[n - 1] > prev:
                        expect = dpp[n - 1]
                        break
                    prev = dpp[n - 1]
            assert out.reward[b, i].item() == pytest.approx(expect)


def test_egr_on_a_real_gp_gives_optimistic_stepping_stones():
    env = RoverEnv(batch_size=4)
    obs = env.reset(seed=0)
    model = ExactGPRewardModel(10, 3)
    cfg = ShapingConfig(alpha=1.0)
    g_minus, g_plus, sigma = model_estimates(
        model, cfg, FeatureConfig(), env.positions, obs, world=(30.0, 30.0)
    )
    # no data: mean 0, std at the prior (1 > 0.4, so clipped to 1 at most 1.2): D++(1) = alpha * 1
    torch.testing.assert_close(g_minus, torch.zeros(4, 10, dtype=torch.float64))
    torch.testing.assert_close(g_plus, torch.ones(4, 10, 9, dtype=torch.float64))
    out = algorithm1(torch.zeros(4, dtype=torch.float64), g_minus, g_plus, sigma)
    assert (out.partners == 1).all() and (out.reward == 1.0).all()
