"""Counterfactual-fidelity diagnostics: hand-made batches with known answers, the functional form
as a self-check, and the columns of a short run."""

from __future__ import annotations

import csv
import math

import pytest
import torch
from hydra import compose, initialize_config_module

from egr_gp.shaping import Counterfactuals
from egr_gp.shaping.rules import Shaped
from egr_gp.training import cli
from egr_gp.training import metrics as M
from egr_gp.training.diagnostics import (
    counterfactual_diagnostics,
    per_rover_cosine,
    rmse,
    roc_auc,
    spearman,
)


def test_auc_on_hand_made_scores():
    pos = torch.tensor([True, True, False, False])
    assert roc_auc(torch.tensor([3.0, 4.0, 1.0, 2.0]), pos) == 1.0  # perfectly separated
    assert roc_auc(torch.tensor([1.0, 2.0, 3.0, 4.0]), pos) == 0.0  # perfectly reversed
    # pairs (pos, neg): (2,1) win, (2,3) loss, (4,1) win, (4,3) win -> 3 of 4
    assert roc_auc(torch.tensor([2.0, 4.0, 1.0, 3.0]), pos) == 0.75
    assert roc_auc(torch.full((4,), 7.0), pos) == 0.5  # a constant score: every pair a tie
    assert math.isnan(roc_auc(torch.rand(4), torch.zeros(4, dtype=torch.bool)))  # one class


def test_spearman_rmse_and_cosine_on_hand_made_values():
    a = torch.tensor([1.0, 2.0, 3.0, 4.0])
    assert spearman(a, a**3) == pytest.approx(1.0)  # monotone: rank correlation 1
    assert spearman(a, -a) == pytest.approx(-1.0)
    assert math.isnan(spearman(a, torch.ones(4)))
    assert rmse(torch.tensor([1.0, 3.0]), torch.tensor([0.0, 0.0])) == pytest.approx(math.sqrt(5))
    assert math.isnan(rmse(None, a))
    # two rovers: rover 0's gradients parallel (cos 1), rover 1's orthogonal (cos 0) -> mean 0.5
    g1 = [torch.tensor([[1.0, 0.0], [0.0, 1.0]]), torch.tensor([[2.0], [0.0]])]
    g2 = [torch.tensor([[2.0, 0.0], [1.0, 0.0]]), torch.tensor([[4.0], [0.0]])]
    assert per_rover_cosine(g1, g2) == pytest.approx(0.5)
    zero = [torch.zeros(2, 2), torch.zeros(2, 1)]
    assert per_rover_cosine(g1, [g1[0], g1[1]]) == pytest.approx(1.0)
    assert math.isnan(per_rover_cosine(zero, g2))


def test_counterfactual_diagnostics_on_a_hand_made_batch():
    # one world, one step, two rovers, K = 2
    true = Counterfactuals(
        g=torch.tensor([[4.0]]),
        g_minus=torch.tensor([[[1.0, 4.0]]]),
        g_plus=torch.tensor([[[[6.0, 7.0], [4.0, 9.0]]]]),
        std=None,
        g_plus_mean=torch.tensor([[[[6.0, 7.0], [4.0, 9.0]]]]),
    )
    used = true._replace(
        g_minus=torch.tensor([[[2.0, 2.0]]]), g_plus_mean=torch.tensor([[[[6.0, 7.0], [4.0, 5.0]]]])
    )
    shaped = Shaped(torch.tensor([[[0.0, 5.0]]]), torch.tensor([[[0, 2]]]), {})
    reference = Shaped(torch.tensor([[[3.0, 2.5]]]), torch.tensor([[[0, 2]]]), {})
    d = counterfactual_diagnostics(used, shaped, true, reference)
    assert d[M.DIAG_GMINUS_RMSE] == pytest.approx(math.sqrt((1 + 4) / 2))
    assert d[M.DIAG_GMINUS_RMSE_TRIVIAL] == pytest.approx(math.sqrt((9 + 0) / 2))
    assert d[M.DIAG_GPLUS_RMSE] == pytest.approx(math.sqrt(16 / 4))
    assert d[M.DIAG_STONE_AUC] == 1.0  # the stepping-stone rover got the higher reward
    assert d[M.DIAG_PARTNERS_AGREE] == 1.0
    assert d[M.DIAG_REWARD_SPEARMAN] == pytest.approx(-1.0)  # two values, opposite order
    no_stones = shaped._replace(partners=None)  # a rule without stepping stones picks n = 0
    assert (
        counterfactual_diagnostics(used, no_stones, true, reference)[M.DIAG_PARTNERS_AGREE] == 0.5
    )


TINY = [
    "experiment=none",
    "env.n_rovers=6",
    "env.episode_length=30",
    "env.layout.n_pois=6",
    "env.layout.coupling=2",
    "trainer.iterations=4",
    "trainer.batch_size=16",
    "trainer.progress=false",
    "trainer.figures=false",
    "trainer.diagnostics=true",
]


@pytest.mark.parametrize("reward", ["dpp", "egr", "nn", "d", "g"])
def test_a_short_run_writes_every_diagnostic(tmp_path, reward):
    method = {"egr": "egr_sparse"}.get(reward, reward)
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        cfg = compose("config", overrides=[*TINY, f"method={method}"])
    cli.run(cfg, tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    assert all(c in rows[0] for c in M.DIAG_COLUMNS)
    value = lambda r, c: float(r[c]) if r[c] != "" else math.nan  # noqa: E731
    for r in rows:
        if reward == "dpp":  # the functional form against itself
            assert value(r, M.DIAG_GRAD_COSINE) == pytest.approx(1.0, abs=1e-6)
            assert value(r, M.DIAG_PARTNERS_AGREE) == 1.0
            assert value(r, M.DIAG_REWARD_SPEARMAN) == pytest.approx(1.0)
            assert value(r, M.DIAG_GMINUS_RMSE) == 0.0 and value(r, M.DIAG_GPLUS_RMSE) == 0.0
        elif reward in ("egr", "nn"):  # estimates: finite and imperfect
            for c in (M.DIAG_GRAD_COSINE, M.DIAG_PARTNERS_AGREE, M.DIAG_GMINUS_RMSE):
                assert math.isfinite(value(r, c)), c
            assert value(r, M.DIAG_GRAD_COSINE) < 1 and value(r, M.DIAG_PARTNERS_AGREE) < 1
        elif reward == "g":  # G estimates nothing: blank
            assert r[M.DIAG_GMINUS_RMSE] == "" and r[M.DIAG_GPLUS_RMSE] == ""
        else:  # d: the true difference, no D++ estimates
            assert value(r, M.DIAG_GMINUS_RMSE) == 0.0 and r[M.DIAG_GPLUS_RMSE] == ""
        assert value(r, M.DIAG_GMINUS_RMSE_TRIVIAL) >= 0
