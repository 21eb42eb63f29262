"""python -m paper.reproduce: sweep sizes, progress on the terminal while the sweeps log to
files, and the profiles' checks."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
import yaml

from paper import reproduce


def test_sweep_size_counts_the_multirun_grid():
    sweep = {"seeds": 3, "overrides": ["method=a,b", "reward.std_range=[0.1,0.2]", "x=1,2,3"]}
    assert reproduce.sweep_size(sweep) == 3 * 2 * 3  # the bracketed list is one value
    paper = reproduce.load_profile("paper")
    assert reproduce.sweep_size(paper["sweeps"]["coupling_sweep"]) == 8 * 3 * 10
    assert reproduce.sweep_size(paper["sweeps"]["coupling_sweep_learned"]) == 8 * 4 * 10
    ablations = reproduce.load_profile("ablations")
    assert reproduce.sweep_size(ablations["sweeps"]["variants_tight"]) == 6 * 5


def test_a_grouped_sweep_runs_below_its_group_and_is_reported_with_it(tmp_path):
    """coupling_sweep_learned (group: coupling_sweep) writes into <root>/coupling_sweep/<name>:
    egr-report files its runs under the group, beside the group's own."""
    from egr_gp.report.runs import scan_runs

    paper = reproduce.load_profile("paper")
    part = paper["sweeps"]["coupling_sweep_learned"]
    assert part["group"] == "coupling_sweep" and "group" not in paper["sweeps"]["uniform"]
    root = tmp_path / "r"
    assert reproduce.sweep_dir(root, "coupling_sweep_learned", part) == (
        root / "coupling_sweep" / "coupling_sweep_learned"
    )
    assert reproduce.sweep_dir(root, "uniform", paper["sweeps"]["uniform"]) == root / "uniform"
    cmd = reproduce.sweep_command(root, "coupling_sweep_learned", part, 2)
    assert f"hydra.sweep.dir={root / 'coupling_sweep' / 'coupling_sweep_learned'}" in cmd
    quick = reproduce.load_profile("quick")
    assert quick["sweeps"]["coupling_sweep_learned"]["group"] == "coupling_sweep"
    # two runs, one in the group's own directory and one in its part's: one sweep to the report
    for d in (
        root / "coupling_sweep" / "0_dpp_seed0",
        part_dir := reproduce.sweep_dir(root, "coupling_sweep_learned", part) / "0_egr_seed0",
    ):
        d.mkdir(parents=True)
        (d / "metrics.csv").write_text("iteration,objective_mean\n0,1.0\n")
    runs, _ = scan_runs(root, allow_partial=True)
    assert {r.sweep for r in runs} == {"coupling_sweep"} and len(runs) == 2
    assert any(r.path == part_dir for r in runs)


@pytest.mark.slow
def test_progress_is_shown_while_the_sweep_logs_to_a_file(tmp_path):
    profile = tmp_path / "tiny.yaml"
    tiny = [
        "env.n_rovers=3",
        "env.episode_length=4",
        "env.layout.n_pois=3",
        "trainer.iterations=2",
        "trainer.batch_size=2",
        "trainer.progress=false",
    ]
    profile.write_text(
        yaml.safe_dump(
            {"seeds": 2, "n_jobs": 1, "sweeps": {"s": {"overrides": [*tiny, "method=g,d"]}}}
        )
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "paper.reproduce",
            "--profile",
            str(profile),
            "--root",
            str(tmp_path / "runs"),
            "--no-report",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "4/4" in proc.stderr and "all sweeps" in proc.stderr  # runs done / total
    log = (tmp_path / "runs" / "s.log").read_text()
    assert "Launching jobs" in log and "0_g_seed0/seed0 done" in log  # the sweep logs to its file
    assert "Launching jobs" not in proc.stderr
    # the seed axis: one process per method, each seed in its own directory
    assert len(list((tmp_path / "runs" / "s").glob("*/seed*/eval_trajectory.pt"))) == 4
    # the sweep's time is data: seconds, exit status, the command that reruns it, date, workers
    import json

    timing = json.loads((tmp_path / "runs" / "timings.json").read_text())["s"]
    assert set(timing) == {
        *("wall_s", "returncode", "command", "date", "workers"),
        *("runs", "runs_already_finished"),
    }
    assert timing["wall_s"] > 0 and timing["returncode"] == 0 and "--only s" in timing["command"]
    assert timing["runs"] == 4 and timing["runs_already_finished"] == 0
    # and the invocation's own: at least its part's time, every run, none found finished
    total = json.loads((tmp_path / "runs" / "timings.json").read_text())["_total"]
    assert total["wall_s"] >= timing["wall_s"] and total["sweeps"] == ["s"]
    assert total["runs"] == 4 and total["runs_already_finished"] == 0
    assert total["command"].startswith("python -m paper.reproduce --profile ")
    assert (
        total["command"].endswith("--n-jobs 1 --no-report") and total["report_returncode"] is None
    )
    # the same command again finds every run finished: the part keeps the time that ran them,
    # the invocation records its own (seconds), with every run found finished
    again = subprocess.run(proc.args, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "every run was finished; its time is kept" in again.stdout
    timings = json.loads((tmp_path / "runs" / "timings.json").read_text())
    assert timings["s"] == timing
    assert timings["_total"]["runs_already_finished"] == 4


@pytest.mark.parametrize("group", ["a/b", "", 3])
def test_a_group_that_is_not_a_plain_name_is_refused(tmp_path, group):
    path = tmp_path / "p.yaml"
    sweeps = {"s": {"group": group, "overrides": ["method=g"]}}
    path.write_text(yaml.safe_dump({"seeds": 1, "sweeps": sweeps}))
    with pytest.raises(ValueError, match=r"sweep 's': group .* is not a plain name"):
        reproduce.load_profile(str(path))


@pytest.mark.parametrize(
    "sweeps",
    [
        {"s": {"group": "typo", "overrides": ["method=g"]}},  # no such sweep
        {  # a part of a part
            "a": {"overrides": ["method=g"]},
            "b": {"group": "a", "overrides": ["method=d"]},
            "c": {"group": "b", "overrides": ["method=d"]},
        },
    ],
)
def test_a_group_must_name_a_sweep_that_is_not_a_part(tmp_path, sweeps):
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump({"seeds": 1, "sweeps": sweeps}))
    with pytest.raises(ValueError, match=r"group '(typo|b)' must name another sweep"):
        reproduce.load_profile(str(path))


def _profile(tmp_path, names):
    """A one-seed profile whose sweeps are ``names`` (each would train method=g)."""
    path = tmp_path / "p.yaml"
    sweeps = {name: {"overrides": ["method=g"]} for name in names}
    path.write_text(yaml.safe_dump({"seeds": 1, "sweeps": sweeps}))
    return path


@pytest.mark.parametrize("only", ["", ",,", " , "])
def test_only_naming_no_sweep_is_refused(tmp_path, capsys, only):
    """--only '' ran the whole profile and --only ',,' nothing; both are refused."""
    profile = _profile(tmp_path, ["a", "b"])
    argv = ["--profile", str(profile), "--root", str(tmp_path / "r"), "--only", only, "--dry-run"]
    assert reproduce.main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.strip() == (
        f"reproduce: error: --only names no sweep; sweeps of profile {profile}: a, b"
    )
    assert "[reproduce]" not in captured.out  # no sweep command printed


@pytest.mark.parametrize("name", ["../../escape", "a/b", "..", "", "a\\b", "a,b", 7])
def test_a_sweep_name_that_is_not_plain_is_refused_when_loaded(tmp_path, capsys, name):
    """A sweep writes into <root>/<name>: a name with a path separator, '..', a comma (a Hydra
    sweep) or none at all would put it elsewhere."""
    profile = _profile(tmp_path, ["ok", name])
    with pytest.raises(ValueError, match=f"sweep name {re.escape(repr(name))} is not plain"):
        reproduce.load_profile(str(profile))
    root = tmp_path / "deep" / "root"
    assert reproduce.main(["--profile", str(profile), "--root", str(root), "--dry-run"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("reproduce: error:") and "names must be letters" in line
    assert sorted(tmp_path.iterdir()) == [profile]


def test_a_second_reproduction_into_a_root_in_use_is_refused(tmp_path, capsys):
    root = tmp_path / "root"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from egr_gp.training.rundir import DirectoryLock as L; "
            "L(sys.argv[1], 'reproduction root').acquire(); print('held', flush=True); "
            "time.sleep(60)",
            str(root),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        before = sorted(p.name for p in root.iterdir())
        rc = reproduce.main(["--profile", "quick", "--root", str(root), "--no-report"])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1
        assert err[0].startswith(f"reproduce: error: {root} is in use by another process")
        assert f"pid {holder.pid}" in err[0]
        assert sorted(p.name for p in root.iterdir()) == before  # no sweep, log or timings
    finally:
        holder.kill()
        holder.wait()


def test_reproduce_refuses_zero_jobs_and_malformed_profiles(tmp_path, capsys):
    assert reproduce.main(["--profile", "quick", "--n-jobs", "0", "--dry-run"]) == 2
    assert "--n-jobs must be >= 1" in capsys.readouterr().err
    root = tmp_path / "dry"
    assert reproduce.main(["--profile", "quick", "--dry-run", "--root", str(root)]) == 0
    assert not root.exists()  # a dry run creates nothing
    for text in (
        "seeds: many\nsweeps: {a: {}}\n",
        "- a\n- b\n",
        "sweeps: {a: [1, 2]}\nseeds: 2\n",
        "seeds: 2\nsweeps: {a: {overrides: x=1}}\n",
        "{unclosed: [\n",
    ):
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        assert reproduce.main(["--profile", str(bad), "--dry-run"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("reproduce: error: profile"), err


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "seeds: 2\nsweeps: {a: {overrides: [x=1]}, a: {overrides: [x=2]}}\n",
            "'a' is given twice",
        ),
        ("seeds: 2\nseeds: 3\nsweeps: {a: {}}\n", "'seeds' is given twice"),
        ("seeds: 2\ncoupling: 1\nsweeps: {a: {}}\n", "unknown keys ['coupling']"),
        ("seeds: 2\nsweeps: {a: {overides: [x=1]}}\n", "sweep 'a': unknown keys ['overides']"),
        ("seeds: 2\nsweeps: {a: {overrides: [hydra.sweep.dir=/tmp/x]}}\n", "sets where runs go"),
        ("seeds: 2\noverrides: [hydra.run.dir=/tmp/x]\nsweeps: {a: {}}\n", "sets where runs go"),
    ],
)
def test_a_profile_with_a_key_twice_an_unknown_key_or_its_own_run_dir_is_refused(
    tmp_path, capsys, text, message
):
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    assert reproduce.main(["--profile", str(bad), "--dry-run", "--root", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "r").exists()


def test_a_profile_larger_than_any_profile_is_refused_before_parsing(tmp_path, capsys):
    big = tmp_path / "big.yaml"
    big.write_text("seeds: 2\nsweeps: {a: {}}\n" + "#" * (reproduce.MAX_PROFILE_BYTES + 1))
    assert reproduce.main(["--profile", str(big), "--dry-run"]) == 2
    assert "more than a profile's" in capsys.readouterr().err


def test_the_shipped_profiles_pass_the_strict_reading():
    for name in ("quick", "paper", "ablations"):
        assert reproduce.load_profile(name)["sweeps"]
