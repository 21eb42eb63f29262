"""``egr_gp.report.windows``: per-seed window means, then the mean over seeds."""

import math
from pathlib import Path

import numpy as np
import pytest

from egr_gp.report import windows as W
from egr_gp.report.runs import Run
from egr_gp.training import metrics as M


def _run(method, seed, values):
    it = np.arange(len(values), dtype=float)
    return Run(
        path=Path(f"/x/{method}_{seed}"),
        sweep="w",
        overrides={"method": method, "trainer.seed": str(seed)},
        metrics={M.ITERATION: it, M.DIAG_GRAD_COSINE: np.asarray(values, dtype=float)},
    )


def test_window_means_per_seed_then_over_seeds_with_blanks_left_out():
    runs = [_run("dpp", s, np.arange(10) + 10.0 * s) for s in range(3)]
    blank = np.arange(10.0)
    blank[:5] = np.nan  # seed 3: no value in the first window, values in the second
    runs.append(_run("dpp", 3, blank))
    runs += [_run("g", s, np.full(10, 0.5)) for s in range(2)]
    rows = W.window_rows(runs, (M.DIAG_GRAD_COSINE,), [(0, 4), (5, 9)])
    by = {(r["method"], r["window"]): r for r in rows}
    first = by[("D++ (functional form)", "0-4")]
    assert first["mean"] == pytest.approx(12.0) and first["seeds"] == "3/4"  # 2, 12, 22
    second = by[("D++ (functional form)", "5-9")]  # 7, 17, 27 and seed 3's 7
    assert second["mean"] == pytest.approx((7 + 17 + 27 + 7) / 4) and second["seeds"] == "4/4"
    half = 3.182 * np.std([7, 17, 27, 7], ddof=1) / 2  # t(0.975, 3) * s / sqrt(4)
    assert second["hi"] - second["mean"] == pytest.approx(half, rel=1e-3)
    assert by[("G", "0-4")]["mean"] == 0.5
    table = W.markdown(rows, [(0, 4), (5, 9)])
    assert "| w | - | D++ (functional form) | diag_grad_cosine | 12.00 / 14.50 |" in table


def test_a_missing_column_is_blank_not_zero():
    rows = W.window_rows([_run("g", 0, np.ones(4))], (M.DIAG_STONE_AUC,), [(0, 3)])
    assert math.isnan(rows[0]["mean"]) and rows[0]["seeds"] == "0/1"


@pytest.mark.parametrize("spec", ["0-", "5-2", "a-b", "3", "-1-4"])
def test_bad_windows_are_named_and_exit_2(spec, capsys):
    assert W.main(["/nowhere", f"--windows={spec}"]) == 2
    assert "--windows" in capsys.readouterr().err


def _on_disk(root, name, values):
    d = root / "sweep" / name
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text(f"- method=g\n- trainer.seed={name}\n")
    rows = ["iteration,objective_mean,diag_grad_cosine"]
    rows += [f"{i},1.0,{v}" for i, v in enumerate(values)]
    (d / "metrics.csv").write_text("\n".join(rows) + "\n")


def test_the_command_prints_writes_and_names_bad_columns_and_paths(tmp_path, capsys):
    _on_disk(tmp_path / "m", "0", [0.2, 0.4, 0.6, 0.8])
    _on_disk(tmp_path / "m", "1", [0.4, 0.6, 0.8, 1.0])
    root = str(tmp_path / "m")
    assert W.main([root, "--windows", "0-1,2-3", "--columns", "diag_grad_cosine"]) == 0
    assert "| sweep | - | G | diag_grad_cosine | 0.40 / 0.80 | 2/2 |" in capsys.readouterr().out
    assert W.main([root, "--columns", "diag_grad_cosin"]) == 2
    assert "diag_grad_cosin" in capsys.readouterr().err
    bad = str(tmp_path / "no" / "such" / "dir" / "w.csv")
    assert W.main([root, "--windows", "0-3", "--csv", bad]) == 2
    assert "--csv" in capsys.readouterr().err
    good = tmp_path / "w.csv"
    assert (
        W.main([root, "--windows", "0-3", "--columns", "diag_grad_cosine", "--csv", str(good)]) == 0
    )
    assert "0.6" in good.read_text() and "2/2" in good.read_text()
