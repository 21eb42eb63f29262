"""``trainer.diagnostics_every``: the diagnostics at every k-th iteration, blanks between, the
training untouched (to the bit), also beside ``reward.plus_queries=needed``."""

from __future__ import annotations

import math

import pytest
from golden import run_case

from egr_gp.training import metrics as M
from egr_gp.training.api import compose_config

TRAINING = ("objective_mean", "loss", "shaped_reward_mean", "partners_mean", "policy_std")


def _is_blank(v: str) -> bool:
    return v == "" or math.isnan(float(v))


@pytest.mark.parametrize("name", ["egr_sparse_needed", "egr_team_botorch_near_needed"])
def test_diagnostics_every_k_beside_needed_queries(name):
    """With plus_queries=needed the diagnostics at iterations 0, 3 compare every z_{+n} with the
    functional form; the training rows are those of the run without diagnostics, to the bit."""
    plain = run_case(name)
    diag = run_case(name, ["trainer.diagnostics=true", "trainer.diagnostics_every=3"])
    for seed, rows in diag.items():
        for row, base in zip(rows, plain[seed], strict=True):
            assert {k: row[k] for k in TRAINING} == {k: base[k] for k in TRAINING}
            at = int(row["iteration"]) % 3 == 0
            for column in M.DIAG_COLUMNS:
                assert _is_blank(row[column]) != at, (seed, row["iteration"], column)
            if at:  # a real comparison: the estimates are not the functional form's
                assert 0 < float(row[M.DIAG_GPLUS_RMSE]) < 100
                assert -1 <= float(row[M.DIAG_GRAD_COSINE]) <= 1


def test_diagnostics_every_k_are_those_of_every_iteration_at_those_iterations():
    """Every k-th iteration's diagnostics are the every-iteration run's at the same iterations
    (the same training, the same comparison), and the other iterations are blank."""
    every = run_case("egr_local_eq4")  # diagnostics at every iteration
    sparse = run_case("egr_local_eq4", ["trainer.diagnostics_every=2"])
    for seed, rows in sparse.items():
        for row, full in zip(rows, every[seed], strict=True):
            if int(row["iteration"]) % 2 == 0:
                assert row == full
            else:
                assert all(_is_blank(row[c]) for c in M.DIAG_COLUMNS)
                assert {k: row[k] for k in TRAINING} == {k: full[k] for k in TRAINING}


@pytest.mark.parametrize("value", [0, -2])
def test_a_bad_diagnostics_every_is_refused_naming_the_field(value):
    with pytest.raises(ValueError, match=r"^trainer.diagnostics_every must be an integer >= 1"):
        compose_config(["experiment=none", f"trainer.diagnostics_every={value}"])


def test_needed_queries_with_diagnostics_at_every_iteration_are_refused():
    with pytest.raises(ValueError, match=r"diagnostics_every > 1 .*or trainer.diagnostics_plus"):
        compose_config(
            [
                "experiment=none",
                "method=egr_sparse",
                "reward.plus_queries=needed",
                "trainer.diagnostics=true",
            ]
        )


@pytest.mark.slow  # six short trainings
@pytest.mark.parametrize("name", ["egr_local_eq4_needed", "egr_team_botorch_near_needed"])
def test_queried_diagnostics_beside_needed_queries_ask_nothing_more(name):
    """trainer.diagnostics_plus=queried: the diagnostics at every iteration beside
    plus_queries=needed, the training rows those of the run without diagnostics (to the bit);
    at the iterations the every-z_{+n} run also scores, every diagnostic but diag_gplus_rmse is
    its (they read z_{-i} and the rewards; z_{-i} to the last bits, asked in another batch), and
    diag_gplus_rmse is the RMSE over the queried z_{+n} only, a different number."""
    plain = run_case(name)
    queried = run_case(name, ["trainer.diagnostics=true", "trainer.diagnostics_plus=queried"])
    every = run_case(name, ["trainer.diagnostics=true", "trainer.diagnostics_every=3"])
    same = [c for c in M.DIAG_COLUMNS if c != M.DIAG_GPLUS_RMSE]
    differ = 0
    for seed, rows in queried.items():
        for row, base, full in zip(rows, plain[seed], every[seed], strict=True):
            assert {k: row[k] for k in TRAINING} == {k: base[k] for k in TRAINING}
            assert not any(_is_blank(row[c]) for c in M.DIAG_COLUMNS), row["iteration"]
            if int(row["iteration"]) % 3 == 0:
                got = {c: float(row[c]) for c in same}
                assert got == pytest.approx({c: float(full[c]) for c in same}, rel=1e-12)
                differ += row[M.DIAG_GPLUS_RMSE] != full[M.DIAG_GPLUS_RMSE]
    assert differ  # the queried z_{+n} are not every z_{+n}


def test_a_bad_diagnostics_plus_is_refused_naming_the_field():
    with pytest.raises(ValueError, match=r"^trainer.diagnostics_plus must be one of every.queried"):
        compose_config(["experiment=none", "trainer.diagnostics_plus=all"])


def test_a_trainer_built_directly_refuses_a_bad_diagnostics_plus(tmp_path):
    """The Trainer's own check (for configs that skipped the config checks) names the field;
    before it, a value other than every read as queried."""
    from egr_gp.training.trainer import Trainer

    cfg = compose_config(
        [
            "experiment=none",
            "method=egr_sparse",
            "reward.plus_queries=needed",
            "trainer.diagnostics=true",
            "trainer.diagnostics_plus=queried",
        ]
    )
    cfg.trainer.diagnostics_plus = "Every"
    with pytest.raises(ValueError, match=r"^trainer.diagnostics_plus must be one of"):
        Trainer(cfg, tmp_path)
