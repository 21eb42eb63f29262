"""Smoke test of the reward-model benchmark: it runs, and compares GPyTorch three ways."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_reward_model_benchmark_compares_gpytorch_three_ways():
    out = subprocess.run(
        [sys.executable, "benchmarks/reward_model_cost.py", "--quick"],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 1
    figures = json.loads(lines[0])
    for way in ("default", "chol", "love"):
        assert figures[f"{way}_first_over_ours"] > 0 and figures[f"{way}_cached_over_ours"] > 0
    assert figures["chol_std_err"] < 1e-6 and figures["love_std_err"] < 1e-6  # exact ways agree
    assert figures["fit_lbfgs_nll"] <= figures["fit_adam_nll"] + 1e-6  # L-BFGS fits no worse
