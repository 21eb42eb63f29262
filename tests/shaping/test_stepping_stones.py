"""Algorithm 1 on scripted estimates: every branch of the paper's loop, and the config checks."""

from __future__ import annotations

import pytest
import torch

from egr_gp.shaping import ShapingConfig, algorithm1, validate_shaping_config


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


@pytest.mark.parametrize("where", ["g", "g_minus", "g_plus", "sigma"])
def test_nan_estimates_are_refused_not_skipped(where):
    args = {
        "g": torch.tensor([1.0]),
        "g_minus": torch.tensor([[0.5]]),
        "g_plus": torch.tensor([[[1.0, 2.0]]]),
        "sigma": torch.tensor([[[0.5, 0.5]]]),
    }
    args[where] = args[where].clone().fill_(float("nan"))
    with pytest.raises(ValueError, match=f"{where} holds NaN"):
        algorithm1(args["g"], args["g_minus"], args["g_plus"], args["sigma"], 0.1)
