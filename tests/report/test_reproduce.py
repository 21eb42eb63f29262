"""egr-reproduce: sweep sizes, and progress on the terminal while the sweeps log to files."""

from __future__ import annotations

import subprocess
import sys

import yaml

from egr_gp.report import reproduce


def test_sweep_size_counts_the_multirun_grid():
    sweep = {"seeds": 3, "overrides": ["method=a,b", "reward.std_range=[0.1,0.2]", "x=1,2,3"]}
    assert reproduce.sweep_size(sweep) == 3 * 2 * 3  # the bracketed list is one value
    paper = reproduce.load_profile("paper")
    assert reproduce.sweep_size(paper["sweeps"]["coupling_sweep"]) == 8 * 3 * 10
    assert reproduce.sweep_size(paper["sweeps"]["variants_tight"]) == 6 * 5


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
            "egr_gp.report.reproduce",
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
    assert "Launching jobs" in log and "0_g_seed0 done" in log  # the sweep logs to its file
    assert "Launching jobs" not in proc.stderr
    assert len(list((tmp_path / "runs" / "s").glob("*/eval_trajectory.pt"))) == 4
