"""``python -m paper.calibrate_coupling``: the coupling sweep's per-coupling worlds, its
criteria on hand-made per-seed numbers (the POI bar on the interval's lower end, the margin only
from coupling 3), bad input in one line, and one tiny end-to-end run (slow)."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math

import numpy as np
import pytest

from paper import calibrate_coupling as CC
from paper.calibration import compose_config

PROG = "python -m paper.calibrate_coupling: error: "
Z = np.array([-1.0, 1.0] * 5)  # 10 seeds, mean 0


def _bad(capsys, argv) -> str:
    with pytest.raises(SystemExit) as e:
        CC.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(PROG), err
    return err


def test_each_coupling_gets_its_world_from_the_experiments_tables():
    import yaml

    from egr_gp.training.config import _by_coupling
    from paper.configs import PAPER_CONF

    text = (PAPER_CONF / "experiment" / "coupling_sweep.yaml").read_text()
    spec = yaml.safe_load(text)
    for c in CC.COUPLINGS:
        cfg = compose_config(["experiment=coupling_sweep", f"env.layout.coupling={c}"])
        table = lambda v, c=c: _by_coupling(c, yaml.safe_load(v.split(",", 1)[1][:-1]))  # noqa: E731
        assert cfg.env.layout.coupling == c
        assert cfg.env.episode_length == table(spec["env"]["episode_length"])
        assert cfg.env.n_rovers == table(spec["env"]["n_rovers"]) >= c + 1
        assert cfg.env.layout.n_pois == table(spec["env"]["layout"]["n_pois"])
        assert cfg.trainer.iterations == table(spec["trainer"]["iterations"])
    with pytest.raises(Exception, match="couplings \\[2, 3, 4, 5, 6, 7, 8, 9\\] only"):
        compose_config(["experiment=coupling_sweep", "env.layout.coupling=10"])


def test_the_poi_bar_is_judged_on_the_lower_end_of_the_t_interval():
    dpp = 5 + Z
    # mean 1.2, t half-width 2.262 * sd / sqrt(10): sd 0.1 clears the bar, sd 0.5 does not
    assert CC.judge(1.2 + 0.1 * Z, dpp, None, coupling=2)["pois_ok"] is True
    low = CC.judge(1.2 + 0.5 * Z, dpp, None, coupling=2)
    assert low["dpp_pois"] == pytest.approx(1.2) and low["dpp_pois_lo"] < 1.0
    assert low["pois_ok"] is False and low["verdict"] is False


def test_the_margin_over_d_is_asked_from_coupling_3_only():
    pois, dpp = 3 + 0.1 * Z, 6 + 0.2 * Z
    at2 = CC.judge(pois, dpp, None, coupling=2)
    assert at2["margin_ok"] == "" and math.isnan(at2["dpp_over_d"]) and at2["verdict"] is True
    far = CC.judge(pois, dpp, 2 + 0.2 * Z, coupling=3)  # 3x D, tight
    assert far["dpp_over_d"] == pytest.approx(3.0) and far["margin_ok"] is True
    near = CC.judge(pois, dpp, 4.5 + 0.2 * Z, coupling=3)  # 1.33x D
    assert near["margin_ok"] is False and near["verdict"] is False


def test_a_d_of_zero_is_cleared_by_any_dpp_above_it_and_the_interval_is_the_reports():
    from egr_gp.report.stats import ratio_ci

    pois, dpp = 3 + 0.1 * Z, 6 + 0.2 * Z
    zero = CC.judge(pois, dpp, 0 * Z, coupling=6)
    assert zero["dpp_over_d"] == math.inf and zero["dpp_over_d_lo"] == math.inf
    assert zero["margin_ok"] is True and zero["verdict"] is True
    assert CC.judge(0 * Z, 0 * Z, 0 * Z, coupling=6)["margin_ok"] is False  # 0 / 0: no interval
    d = np.array([0.0] * 8 + [10.0] * 2)  # 0.8^10 = 11 % of D's resamples have mean 0
    r, lo, hi = CC.margin_interval(dpp, d)
    assert r == pytest.approx(3.0) and lo < 3.0 and hi == math.inf
    d = 2 + 0.5 * Z  # no zero mean: the report's interval (up to the order statistic)
    ref = ratio_ci(dpp, d)
    got = CC.margin_interval(dpp, d)
    assert got[0] == pytest.approx(ref[0]) and got[1] == pytest.approx(ref[1], rel=1e-2)


@pytest.mark.parametrize(
    "argv, named",
    [
        (["--coupling", "1", "--name", "x"], "--coupling must be an integer in [2, 9]"),
        (["--coupling", "10", "--name", "x"], "--coupling must be an integer in [2, 9]"),
        (["--coupling", "6", "--name", "x", "env.layout.coupling=5"], "use --coupling"),
        (["--coupling", "6", "--name", "x", "trainer.iterations=5"], "use --coupling / --iter"),
        (["--coupling", "6", "--name", "x", "experiment=uniform"], "experiment is set by"),
        (["--coupling", "6", "--name", "x", "method=d"], "method is set by"),
        (["--coupling", "6", "--name", "../x"], "--name must be plain"),
        (["--coupling", "6", "--name", "x", "--seeds", "0-9"], "--reporting"),
        (["--coupling", "6", "--name", "x", "--iterations", "0"], "--iterations must be"),
        (["--coupling", "6", "--name", "x", "env.n_rovers=0"], "env.n_rovers"),
    ],
)
def test_bad_input_gives_one_line_and_exit_2(capsys, tmp_path, argv, named):
    table = tmp_path / "t.csv"
    err = _bad(capsys, ["--root", str(tmp_path / "runs"), "--table", str(table), *argv])
    assert named in err, err
    assert not table.exists() and not (tmp_path / "runs").exists()


# a coupling-3 world where D++ and D learn something in a few iterations
TINY = [
    "env.n_rovers=4",
    "env.episode_length=6",
    "env.layout.n_pois=2",
    "env.layout.radius_range=[4.0,6.0]",
    "env.layout.margin=1.0",  # coupling 3's world keeps POIs 5 from the edge: too far at 10 x 10
    "env.world_width=10",
    "env.world_height=10",
    "trainer.batch_size=4",
    "trainer.figures=false",
]


@pytest.mark.slow  # trains D++ and D on 2 seeds for 3 iterations
def test_the_command_trains_dpp_and_d_and_writes_the_row(tmp_path, capsys):
    table = tmp_path / "coupling_sweep.csv"
    argv = ["--coupling", "3", "--seeds", "1000-1001", "--name", "tiny", "--iterations", "3"]
    argv += ["--root", str(tmp_path / "runs"), "--table", str(table), *TINY]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert CC.main(argv) == 0
    line = json.loads(out.getvalue())
    assert line["coupling"] == 3 and line["n_rovers"] == 4 and line["iterations"] == 3
    for seed in ("1000", "1001"):
        rows = list(
            csv.DictReader((tmp_path / "runs" / "dpp" / f"seed{seed}" / "metrics.csv").open())
        )
        assert line["finals"]["pois"][seed] == pytest.approx(float(rows[-1]["pois_observed"]))
        assert (
            "coupling: 3" in (tmp_path / "runs" / "d" / f"seed{seed}" / "config.yaml").read_text()
        )
    assert line["dpp_pois"] == pytest.approx(np.mean(list(line["finals"]["pois"].values())))
    (row,) = list(csv.DictReader(table.open()))
    assert tuple(row) == CC.COLUMNS and row["candidate"] == "tiny" and row["coupling"] == "3"
    assert float(row["dpp_over_d"]) == pytest.approx(line["dpp_over_d"], rel=1e-5)
    capsys.readouterr()  # the run's progress lines
    err = _bad(capsys, argv)  # the same row again: refused, the table unchanged
    assert "already holds candidate 'tiny' at coupling 3" in err
