"""End-to-end smoke tests of the entry points: the demo and the benchmark scripts."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from egr_gp.domain import demo


def test_demo_prints_objective_and_writes_png(tmp_path, capsys):
    assert (
        demo.main(
            ["--seed", "3", "--batch-size", "8", "--episode-length", "20", "--out", str(tmp_path)]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    png = tmp_path / "world.png"
    assert summary["png"] == str(png) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(summary["difference_world0"]) == 10
    assert 0 <= summary["objective_world0"] <= summary["objective_max"]
    # Seeded: rerunning gives the same figures.
    assert (
        demo.main(
            ["--seed", "3", "--batch-size", "8", "--episode-length", "20", "--out", str(tmp_path)]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == summary


def test_demo_bad_input_exits_non_zero(tmp_path, capsys):
    assert demo.main(["--coupling", "0", "--out", str(tmp_path)]) == 2
    assert "layout.coupling must be >= 1" in capsys.readouterr().err


@pytest.mark.slow
def test_env_benchmark_prints_one_json_line():
    out = subprocess.run(
        [sys.executable, "benchmarks/env_throughput.py", "--quick"],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 1
    figures = json.loads(lines[0])
    for key in (
        "agent_steps_per_s_B1",
        "agent_steps_per_s_B64",
        "agent_steps_per_s_B1024",
        "dpp_over_step_B1024_c3",
        "numpy_ref_agent_steps_per_s",
        "B1_over_numpy_ref",
    ):
        assert figures[key] > 0
