"""Algorithm 1 on scripted estimates, the oracle against egr_gp.rewards, and the feature maps."""

from __future__ import annotations

import pytest
import torch

from egr_gp import rewards as R
from egr_gp.env import RoverEnv
from egr_gp.features import FeatureConfig, counterfactual_features
from egr_gp.models import ExactGPRewardModel, OracleRewardModel
from egr_gp.models.base import RewardModel
from egr_gp.shaping import ShapingConfig, algorithm1, model_estimates, validate_shaping_config


def _alg(g, g_minus, g_plus, sigma=None, threshold=0.0):
    t = lambda v: torch.tensor(v, dtype=torch.float64)  # noqa: E731
    return algorithm1(
        t([g]), t([[g_minus]]), t([[g_plus]]), None if sigma is None else t([[sigma]]), threshold
    )


def test_returns_d_when_the_largest_team_does_not_beat_it():
    out = _alg(4.0, 1.0, [10.0, 8.0, 10.0])  # D = 3; D++(3) = 2 <= 3
    assert out.reward.item() == 3.0 and out.partners.item() == 0


def test_returns_the_first_improving_n():
    out = _alg(1.0, 1.0, [1.0, 3.0, 7.0])  # D = 0; D++ = [0, 1, 2]: n=1 not > 0, n=2 > 0
    assert out.partners.item() == 2 and out.reward.item() == pytest.approx(1.0)
    out = _alg(1.0, 1.0, [2.0, 5.0, 7.0])  # D++(1) = 1 > D = 0: n = 1 (not the last improving n)
    assert out.partners.item() == 1 and out.reward.item() == pytest.approx(1.0)


def test_threshold_break_returns_d():
    out = _alg(1.0, 1.0, [1.0, 3.0, 7.0], sigma=[0.9, 0.1, 0.9], threshold=0.5)  # breaks at n=2
    assert out.partners.item() == 0 and out.reward.item() == 0.0
    out = _alg(1.0, 1.0, [1.0, 3.0, 7.0], sigma=[0.9, 0.9, 0.1], threshold=0.5)  # n=2 before break
    assert out.partners.item() == 2


def test_no_improving_n_returns_d():
    # D = 1, D++ = [0.9, 0.8, 1.1]: D++(3) > D so the loop runs; n = 3 is the first improving n
    assert _alg(0.0, -1.0, [0.9, 1.6, 3.3]).partners.item() == 3
    # D = 0.5, D++ = [0.4, 0.3, 0.6]: D++(3) > D, but each D++(n) must beat D++(n-1) starting
    # from D++(0) = D: 0.4 < 0.5, 0.3 < 0.4, 0.6 > 0.3 -> n = 3. Make the last one not improve:
    out = _alg(0.0, -0.5, [0.4, 0.6, 0.9 + 0.0])  # D++ = [0.4, 0.3, 0.3]; D++(3) <= D: early D
    assert out.partners.item() == 0 and out.reward.item() == 0.5
    # The loop runs (D++(3) > D) but no n improves on its predecessor: impossible for K = 3
    # since D++(3) > D and the chain starts at D; with sigma breaking before n = 3 it returns D.
    out = _alg(0.0, -0.5, [0.4, 0.6, 2.1], sigma=[1.0, 1.0, 0.0], threshold=0.5)
    assert out.partners.item() == 0 and out.reward.item() == 0.5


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


def test_oracle_through_algorithm1_equals_rewards():
    env = RoverEnv(batch_size=16)
    env.reset(seed=1)
    gen = torch.Generator().manual_seed(0)
    for _ in range(20):
        env.step(2 * torch.rand(16, 10, 2, generator=gen) - 1)
    args = (env.positions, env.pois, env.values, env.radius, env.coupling)
    g, g_minus, g_plus = OracleRewardModel().counterfactuals(*args, max_partners=9)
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


def test_features_express_removal_and_partners():
    positions = torch.tensor([[[5.0, 5.0], [6.0, 5.0], [20.0, 20.0]]])
    x, xm, xp = counterfactual_features(
        FeatureConfig(count_radius=3.0), positions, None, 2, world=(30.0, 30.0)
    )
    k_max = 3 + 2
    torch.testing.assert_close(x[0, :, 2], torch.tensor([2.0, 2.0, 1.0]) / k_max)
    torch.testing.assert_close(xm[0, :, 2], torch.tensor([1.0, 1.0, 0.0]) / k_max)
    torch.testing.assert_close(
        xp[0, :, :, 2], torch.tensor([[3.0, 4.0], [3.0, 4.0], [2.0, 3.0]]) / k_max
    )
    torch.testing.assert_close(x[0, :, :2], positions[0] / 30.0)
    obs = torch.rand(1, 3, 8)
    s, sm, sp = counterfactual_features(
        FeatureConfig(kind="sensors"), positions, obs, 2, world=(30.0, 30.0)
    )
    raw = lambda f: f / (1 - f)  # noqa: E731 - invert the squash
    torch.testing.assert_close(raw(s[..., 4:]) - raw(sm[..., 4:]), torch.full((1, 3, 4), 0.25))
    torch.testing.assert_close(raw(sp[..., 1, 4:]) - raw(s[..., 4:]), torch.full((1, 3, 4), 0.5))
    torch.testing.assert_close(s[..., :4], sm[..., :4])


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


@pytest.mark.parametrize(
    "change, match",
    [
        ({"alpha": -1.0}, "reward.alpha"),
        ({"std_transform": "tanh"}, "reward.std_transform"),
        ({"std_range": [1.0, 0.5]}, "reward.std_range"),
        ({"threshold": -0.1}, "reward.threshold"),
        ({"max_partners": 0}, "reward.max_partners"),
    ],
)
def test_bad_shaping_config(change, match):
    with pytest.raises(ValueError, match=match):
        validate_shaping_config(ShapingConfig(**change))


def test_std_units_reward_scale_scales_the_clip_range():
    from egr_gp.acquisition import OptimisticUCB, RewardModelAdapter

    model = ExactGPRewardModel(2, 3)
    mean = torch.zeros(2, 4, dtype=torch.float64)
    std = torch.tensor([0.01, 0.05, 0.2, 1.0], dtype=torch.float64).expand(2, 4)
    absolute = OptimisticUCB(RewardModelAdapter(model), 1.0).optimistic(mean, std)
    torch.testing.assert_close(absolute, std.clamp(0.4, 1.2))
    scaled = OptimisticUCB(RewardModelAdapter(model), 1.0, std_unit=0.1).optimistic(mean, std)
    torch.testing.assert_close(scaled, std.clamp(0.04, 0.12))
