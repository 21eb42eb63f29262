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


def _estimates():
    return {
        "g": torch.tensor([1.0]),
        "g_minus": torch.tensor([[0.5]]),
        "g_plus": torch.tensor([[[1.0, 2.0]]]),
        "sigma": torch.tensor([[[0.5, 0.5]]]),
    }


@pytest.mark.parametrize(
    "where, value",
    [("g", "inf"), ("g_minus", "inf"), ("g_minus", "-inf"), ("g_plus", "inf"), ("sigma", "inf")],
)
def test_infinite_estimates_are_refused_like_nan(where, value):
    args = _estimates()
    args[where] = args[where].clone().fill_(float(value))
    with pytest.raises(ValueError, match=f"{where} holds inf"):
        algorithm1(args["g"], args["g_minus"], args["g_plus"], args["sigma"], 0.1)


def test_minus_inf_in_g_plus_switches_stepping_stones_off():
    args = _estimates()
    args["g_plus"] = torch.tensor([[[float("-inf"), 3.0]]])  # D = 0.5, D++(2) = 1
    out = algorithm1(args["g"], args["g_minus"], args["g_plus"], args["sigma"], 0.1)
    assert out.partners.item() == 2
    args["g_plus"] = torch.full((1, 1, 2), float("-inf"))
    out = algorithm1(args["g"], args["g_minus"], args["g_plus"], args["sigma"], 0.1)
    assert out.partners.item() == 0 and out.reward.item() == 0.5  # D


@pytest.mark.parametrize("threshold", [float("nan"), float("inf"), float("-inf")])
def test_threshold_must_be_finite(threshold):
    a = _estimates()
    with pytest.raises(ValueError, match="threshold must be a finite number"):
        algorithm1(a["g"], a["g_minus"], a["g_plus"], a["sigma"], threshold)


def test_no_partners_is_refused():
    with pytest.raises(ValueError, match="K >= 1"):
        algorithm1(torch.ones(2), torch.ones(2, 3), torch.ones(2, 3, 0), None, 0.0)


@pytest.mark.parametrize(
    "where, shape",
    [("g", (2,)), ("g_minus", (1, 2)), ("g_minus", (1,)), ("sigma", (1, 1, 1)), ("sigma", (1, 2))],
)
def test_inconsistent_shapes_are_refused_naming_the_argument(where, shape):
    args = _estimates()
    args[where] = torch.ones(shape)
    with pytest.raises(ValueError, match=rf"{where} must have shape .* to match g_plus"):
        algorithm1(args["g"], args["g_minus"], args["g_plus"], args["sigma"], 0.1)


def test_g_plus_must_be_three_dimensional():
    with pytest.raises(ValueError, match=r"g_plus must be \[B, A, K\]"):
        algorithm1(torch.ones(1), torch.ones(1, 1), torch.ones(1, 2), None, 0.0)


def test_dpp_pays_two_pairs_at_coupling_3_pois_more_than_a_full_team():
    """What the rings' D++ rovers do (paper/README.md, "The concentric rings"): with the functional
    form, Algorithm 1 pays each rover of a PAIR at a coupling-3 POI the POI's whole score (one
    imagined partner completes it, D++(i, 1) = G(z_{+1}) - G(z)), as D pays each rover of a
    full team. Four rovers as two pairs (G = 0) earn 4 x 5; as a team of three and one idle
    rover (G = 5) they earn 3 x 5."""
    from egr_gp.domain.rewards import poi_scores, step_difference_rewards, step_dpp_rewards

    pois = torch.tensor([[10.0, 10.0], [30.0, 30.0]])
    values, radius, coupling = torch.tensor([5.0, 5.0]), torch.tensor([3.0, 3.0]), 3
    world = (pois, values, radius, coupling)

    def shaped(positions):
        pos = torch.tensor(positions)
        g = poi_scores(pos, *world).sum(-1)
        g_minus = g - step_difference_rewards(pos, *world)
        g_plus = g + step_dpp_rewards(pos, *world, 3) * torch.arange(1, 4)
        out = algorithm1(g.reshape(1), g_minus.reshape(1, -1), g_plus.reshape(1, -1, 3))
        return float(g), out.reward[0].tolist()

    far = [50.0, 50.0]
    assert shaped([[10, 11.0], [11, 10.0], [9, 10.0], far]) == (5.0, [5.0, 5.0, 5.0, 0.0])
    assert shaped([[10, 11.0], [11, 10.0], [30, 31.0], [31, 30.0]]) == (0.0, [5.0] * 4)
    g, lone = shaped([[10, 11.0], far, far, far])  # alone: two imagined partners, half of it
    assert g == 0.0 and lone == pytest.approx([2.5, 0.0, 0.0, 0.0])
