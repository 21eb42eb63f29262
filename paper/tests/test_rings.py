"""``python -m paper.rings``: the episode statistics against hand-built positions and
layouts (a team of three at one POI, rovers too few or too far, the team at the best step, the
end and the paths) and against the environment's own scores, the summary over seeds, the logged
curves, bad input in one line, and one tiny end-to-end run of the driver in-process (nn and dpp,
2 seeds, stages of 2 and 4 iterations; marked slow: it trains for about 20 s) with its resume, its
rerun from the kept stages and the refusals of runs it cannot use."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import math
import shutil

import pytest
import torch

from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import ConcentricLayoutConfig, Layout
from egr_gp.report.stats import mean_ci
from paper import rings as R

PROG = "python -m paper.rings: error: "


def _layout(pois, values, radius=1.0, coupling=3, n=3) -> Layout:
    """One world (B = 1) with POIs at ``pois`` ``[P, 2]`` of ``values`` ``[P]``."""
    p = torch.tensor(pois, dtype=torch.float32)[None]
    k = p.shape[1]
    return Layout(
        p,
        torch.tensor(values, dtype=torch.float32)[None],
        torch.full((1, k), radius),
        torch.full((1, k), coupling, dtype=torch.long),
        torch.zeros(1, n, 2),
    )


def _path(*steps) -> torch.Tensor:
    """Positions ``[1, T+1, N, 2]`` from per-step lists of rover positions."""
    return torch.tensor(steps, dtype=torch.float32)[None]


TWO_RINGS = _layout([[5.0, 5.0], [20.0, 20.0]], [5.0, 15.0])
START = [[0.0, 0.0]] * 3
FINE = RoverEnvConfig(min_dist=0.1)  # distances below 1 count in the score


# -- the statistics on hand-built episodes --------------------------------------------------------


def test_three_rovers_on_a_coupling_3_poi_observe_it_as_a_team_of_three():
    s = R.ring_stats(_path(START, [[5.0, 5.0]] * 3, START), TWO_RINGS)
    assert s["pois_v5"] == 1 and s["episodes_v5"] == 1 and s["team_v5"] == 3
    assert s["first_v5"] == 1  # observed after the first move
    assert s["poi0"] == 1 and s["poi0_first"] == 1 and s["poi1"] == 0
    assert s["pois_v15"] == 0 and s["episodes_v15"] == 0 and math.isnan(s["team_v15"])
    assert s["objective"] == pytest.approx(5.0)  # V c / (c closest clamped at min_dist 1)
    assert s["pois_observed"] == 1 and s["team"] == 3 and s["end_at_poi"] == 0


@pytest.mark.parametrize(
    "where",
    [
        [[5.0, 5.0], [5.0, 5.0], [9.0, 9.0]],  # two inside: one short of the coupling
        [[6.0, 5.0], [5.0, 5.0], [5.0, 5.0]],  # the third exactly on the radius: not inside
        [[15.0, 15.0]] * 3,  # far from both
    ],
    ids=["too-few", "on-the-radius", "far"],
)
def test_a_poi_without_its_coupling_strictly_inside_is_not_observed(where):
    s = R.ring_stats(_path(START, where, where), TWO_RINGS)
    assert s["pois_observed"] == 0 and s["episodes_v5"] == 0 and s["objective"] == 0
    assert math.isnan(s["team"]) and math.isnan(s["first_v5"]) and math.isnan(s["poi0_first"])


def test_the_start_counts_only_with_include_start():
    at_poi = [[5.0, 5.0]] * 3
    assert R.ring_stats(_path(at_poi, START), TWO_RINGS)["pois_observed"] == 0
    s = R.ring_stats(_path(at_poi, START), TWO_RINGS, RoverEnvConfig(include_start=True))
    assert s["pois_observed"] == 1 and s["first_step"] == 0


def test_the_team_is_counted_at_the_best_step_not_the_first():
    layout = _layout([[5.0, 5.0]], [5.0], coupling=3, n=4)
    near = [[5.5, 5.0], [4.5, 5.0], [5.0, 5.5], [30.0, 30.0]]  # 3 rovers at 0.5: score 10
    loose = [[5.9, 5.0], [4.1, 5.0], [5.0, 5.9], [5.0, 4.1]]  # 4 rovers at 0.9: score 5.6
    s = R.ring_stats(_path([[0.0, 0.0]] * 4, loose, near), layout, FINE)
    assert s["first_v5"] == 1 and s["team_v5"] == 3
    assert s["objective"] == pytest.approx(5 * 3 / 1.5)


def test_the_end_the_spread_the_paths_and_the_reach():
    layout = _layout([[3.0, 4.0], [20.0, 20.0]], [5.0, 15.0], coupling=1, n=2)
    s = R.ring_stats(_path([[0.0, 0.0], [0.0, 0.0]], [[3.0, 4.0], [0.0, 0.0]]), layout)
    assert s["end_at_poi"] == 0.5 and s["end_pois"] == 1 and s["end_v5"] == 0.5
    assert s["end_v15"] == 0 and s["end_spread"] == pytest.approx(5.0)
    assert s["path_length"] == pytest.approx(2.5) and s["reach"] == pytest.approx(2.5)


def test_one_rover_has_no_spread():
    layout = _layout([[3.0, 4.0]], [5.0], coupling=1, n=1)
    assert math.isnan(R.ring_stats(_path([[0.0, 0.0]], [[1.0, 1.0]]), layout)["end_spread"])


def test_the_statistics_agree_with_the_environment_on_the_rings():
    cfg = RoverEnvConfig(
        n_rovers=6,
        episode_length=12,
        layout=ConcentricLayoutConfig(inner_coupling=2, outer_coupling=1),
    )
    env = RoverEnv(cfg, batch_size=64)
    env.reset(seed=0)
    angle = 2 * math.pi * torch.rand(64, 6, generator=torch.Generator().manual_seed(0))
    for _ in range(12):  # each rover straight out along its own direction
        env.step(torch.stack([angle.cos(), angle.sin()], -1))
    s = R.ring_stats(env.trajectory, env.layout, cfg)
    observed = (env.best_scores > 0).float()
    assert s["pois_observed"] > 1  # the check below means something
    assert s["pois_observed"] == pytest.approx(float(observed.sum(-1).mean()))
    assert s["objective"] == pytest.approx(float(env.episode_objective().mean()), rel=1e-5)
    assert s["pois_v5"] == pytest.approx(float(observed[:, :6].sum(-1).mean()))
    assert s["first_v5"] < s["first_v15"]  # the inner ring is reached first


# -- the summary and the curves -------------------------------------------------------------------


def test_the_summary_is_the_mean_and_t_interval_over_seeds_leaving_blanks_out():
    rows = [
        {"experiment": "x", "method": "nn", "seed": k, "stage": 5, "pois_v5": v, "team_v5": t}
        for k, v, t in [(1000, 1.0, 2.0), (1001, 2.0, math.nan), (1002, 4.0, 3.0)]
    ]
    rows.append({"experiment": "x", "method": "dpp", "seed": 1000, "stage": 5, "pois_v5": 0.5})
    nn, dpp = R.summarise(rows)
    m, lo, hi = mean_ci([1.0, 2.0, 4.0])
    assert (nn["method"], nn["seeds"], nn["pois_v5"]) == ("nn", 3, pytest.approx(7 / 3))
    assert (nn["pois_v5_lo"], nn["pois_v5_hi"]) == (pytest.approx(lo), pytest.approx(hi))
    assert nn["team_v5"] == 2.5 and dpp["seeds"] == 1 and math.isnan(dpp["pois_v5_lo"])


def test_the_curves_are_the_last_tenth_of_the_rows_up_to_the_stage(tmp_path):
    path = tmp_path / "metrics.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["iteration", "objective_mean", "policy_std", "objective_value5"])
        w.writerows([i, float(i), 0.5, 2.0 * i] for i in range(30))
    c = R.curve_stats(path, 20)  # rows 18 and 19
    assert c["train_objective_mean"] == 18.5 and c["train_objective_value5"] == 37.0
    assert c["train_policy_std"] == 0.5 and math.isnan(c["train_pois_observed"])
    with pytest.raises(R.RingsError, match="30 rows, not 31"):
        R.curve_stats(path, 31)


# -- bad input ------------------------------------------------------------------------------------


def _bad(capsys, argv) -> str:
    with pytest.raises(SystemExit) as e:
        R.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert len(err.strip().splitlines()) == 1, err  # no usage block, no traceback
    assert err.startswith(PROG), err
    return err


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--seeds", "5-1"], "--seeds"),
        (["--seeds", "1000"], "at least 2"),
        (["--seeds", "0-4"], "reporting seeds"),
        (["--seeds", "998-1001"], "mixes"),
        (["--methods", "nn,foo"], "--methods"),
        (["--methods", "nn,nn"], "--methods"),
        (["--stages", "100,50"], "--stages"),
        (["--stages", "0,5"], "--stages"),
        (["--stages", "5,5"], "--stages"),
        (["--stages", "a,5"], "--stages"),
        (["--episodes", "0"], "--episodes"),
        (["--episodes", "x"], "--episodes"),
        (["--experiment", "../x"], "--experiment"),
        (["trainer.iterations=5"], "use --stages"),
        (["experiment=uniform"], "use --experiment"),
        (["trainer.seed=3"], "trainer.seed"),
    ],
)
def test_bad_input_is_one_line_naming_the_argument(capsys, tmp_path, argv, names):
    err = _bad(capsys, [*argv, "--root", str(tmp_path / "runs"), "--out", str(tmp_path / "o")])
    assert names in err
    assert not (tmp_path / "runs").exists() and not (tmp_path / "o").exists()


def test_an_unknown_experiment_is_one_line(capsys, tmp_path):
    err = _bad(capsys, ["--experiment", "nope", "--root", str(tmp_path / "runs")])
    assert "nope" in err and not (tmp_path / "runs").exists()


# -- end to end (slow: the fast tests above cover the statistics and the guards) ------------------

TINY = ["env.n_rovers=3", "env.episode_length=6", "trainer.batch_size=4", "trainer.figures=false"]
TINY += ["env.layout.inner_coupling=1", "env.layout.outer_coupling=1"]
SEEDS = (1000, 1001)
ARGS = ["--seeds", "1000-1001", "--methods", "nn,dpp", "--stages", "2,4", "--episodes", "8"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The driver on the tiny concentric world: (argv, stdout, stderr, trainer log, paths)."""
    tmp = tmp_path_factory.mktemp("rings")
    paths = {"root": tmp / "runs", "out": tmp / "out"}
    argv = [*ARGS, "--root", str(paths["root"]), "--out", str(paths["out"]), *TINY]
    logs = io.StringIO()
    handler = logging.StreamHandler(logs)
    logger = logging.getLogger("egr_gp.training.trainer")
    level, _ = logger.level, logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            assert R.main(argv) == 0
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    return argv, out.getvalue(), err.getvalue(), logs.getvalue(), paths


def _rows(path) -> list[dict]:
    return list(csv.DictReader(open(path)))


@pytest.mark.slow  # trains nn and dpp on 2 seeds to 4 iterations (about 20 s, once per module)
def test_the_driver_writes_a_row_per_method_seed_and_stage(tiny):
    _, stdout, _, _, paths = tiny
    rows = _rows(paths["out"] / "rows.csv")
    keys = [(r["method"], int(r["seed"]), int(r["stage"])) for r in rows]
    assert keys == [(m, k, s) for s in (2, 4) for m in ("nn", "dpp") for k in SEEDS]
    for r in rows:
        assert int(r["iteration"]) == int(r["stage"]) and int(r["episodes"]) == 8
        assert 0 <= float(r["pois_v5"]) <= 6 and 0 <= float(r["pois_v15"]) <= 6
        assert {"team_v5", "end_spread", "shaped_return", "policy_std", "poi11"} <= set(r)
        assert {"train_objective_mean", "train_objective_value15"} <= set(r)
    summary = _rows(paths["out"] / "summary.csv")
    assert [(r["method"], r["stage"], r["seeds"]) for r in summary] == [
        ("nn", "2", "2"),
        ("dpp", "2", "2"),
        ("nn", "4", "2"),
        ("dpp", "4", "2"),
    ]
    assert (paths["out"] / "rings.png").stat().st_size > 10_000
    line = json.loads(stdout)
    assert len(stdout.strip().splitlines()) == 1 and line["stages"] == [2, 4]
    assert line["seed_set"] == "tuning" and set(line["last_stage"]) == {"nn", "dpp"}
    assert {"pois_v5", "pois_v15", "team_v5", "objective"} <= set(line["last_stage"]["nn"])


@pytest.mark.slow
def test_each_stage_resumes_the_last_and_keeps_its_checkpoint(tiny):
    _, _, stderr, log, paths = tiny
    resumed = [line for line in log.splitlines() if line.startswith("resumed")]
    resumed = [line for line in resumed if "last.pt" in line]  # not the analyses' loads
    assert len(resumed) == 2 and all(line.endswith("at iteration 2") for line in resumed)
    for method in ("nn", "dpp"):
        d = paths["root"] / method
        assert any(str(d / "seed1000") in line and str(d / "seed1001") in line for line in resumed)
        assert stderr.count(f"training {method}, seeds 1000-1001") == 2
        for k in SEEDS:
            d = paths["root"] / method / f"seed{k}"
            its = [int(r["iteration"]) for r in _rows(d / "metrics.csv")]
            assert its == [0, 1, 2, 3]
            ckpt = d / "checkpoints"
            for name, at in (("stage2.pt", 2), ("stage4.pt", 4), ("last.pt", 4)):
                assert torch.load(ckpt / name, weights_only=True)["iteration"] == at


@pytest.mark.slow
def test_a_run_directory_analysed_alone_gives_its_row_and_keeps_the_generator(tiny):
    _, _, _, _, paths = tiny
    rows = _rows(paths["out"] / "rows.csv")
    last = next(r for r in rows if (r["method"], r["seed"], r["stage"]) == ("nn", "1000", "4"))
    state = torch.get_rng_state()
    found = R.analyse_run(paths["root"] / "nn" / "seed1000", episodes=8)  # its config.yaml
    assert torch.equal(torch.get_rng_state(), state)
    assert found["iteration"] == 4  # checkpoints/last.pt
    for k in ("objective", "pois_v5", "team", "end_spread", "shaped_return", "train_policy_std"):
        assert R._cell(found[k]) == last[k], k


@pytest.mark.slow
def test_a_rerun_reuses_the_stages_and_repeats_the_rows(tiny, tmp_path):
    _, _, _, _, paths = tiny
    root = tmp_path / "runs"
    shutil.copytree(paths["root"], root)
    again = [*ARGS, "--root", str(root), "--out", str(tmp_path / "out"), *TINY]
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        assert R.main(again) == 0
    assert "training" not in err.getvalue()
    assert _rows(tmp_path / "out" / "rows.csv") == _rows(paths["out"] / "rows.csv")


@pytest.mark.slow
def test_runs_the_stages_cannot_use_are_refused_before_anything_runs(tiny, tmp_path, capsys):
    _, _, _, _, paths = tiny
    root = tmp_path / "runs"
    shutil.copytree(paths["root"], root)
    base = [*ARGS, "--root", str(root), "--out", str(tmp_path / "out")]
    err = _bad(capsys, [*base, *TINY[:-1], "env.layout.outer_coupling=2"])
    assert "different config" in err and "env.layout.outer_coupling" in err
    (root / "dpp" / "seed1001" / "checkpoints" / "stage2.pt").unlink()
    err = _bad(capsys, [*base, *TINY])
    assert "past stage 2" in err and "stage2.pt" in err
    assert not (tmp_path / "out").exists()
