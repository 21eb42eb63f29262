"""Smoke test of the reward-model benchmark: it runs, and compares GPyTorch three ways."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def _one_json_line(script: str, *args: str) -> dict:
    """The figures ``script --quick [args]`` prints: exactly one JSON line."""
    out = subprocess.run(
        [sys.executable, script, "--quick", *args],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 1
    return json.loads(lines[0])


@pytest.mark.slow
def test_reward_model_benchmark_compares_gpytorch_three_ways():
    figures = _one_json_line("benchmarks/reward_model_cost.py")
    for way in ("default", "chol", "love"):
        assert figures[f"{way}_first_over_ours"] > 0 and figures[f"{way}_cached_over_ours"] > 0
    assert figures["chol_std_err"] < 1e-6 and figures["love_std_err"] < 1e-6  # exact ways agree
    assert figures["fit_lbfgs_nll"] <= figures["fit_adam_nll"] + 1e-6  # L-BFGS fits no worse


def test_the_refit_benchmark_prints_one_json_line(capsys):
    """benchmarks/refit_cost.py --quick: the default refit and the former one, in one run."""
    module = _benchmark("refit_cost")
    module.main(["--quick"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1
    out = json.loads(lines[0])
    assert out["refits"] == 1 and out["old"]["fit_bound"] == "gpytorch"
    assert out["new_refit_s"] > 0 and out["old_refit_s"] > 0
    # in quick mode both fit 2 steps: the direct and GPyTorch's bound must give the same fit
    assert abs(out["new_nll_per_point"] - out["old_nll_per_point"]) < 2e-4
    assert {"mean", "sd"} <= set(out["dnll_new_old"])


@pytest.mark.slow
def test_the_team_counterfactual_benchmark_times_both_plus_queries(capsys):
    """benchmarks/team_counterfactual_cost.py --quick: plus_queries=all and needed in one run,
    needed estimating a part of the z_{+n} and Algorithm 1 returning the same either way."""
    module = _benchmark("team_counterfactual_cost")
    module.main(["--quick", "--reps", "1"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1
    out = json.loads(lines[0])
    assert out["all_s"] > 0 and out["needed_s"] > 0
    # z_{+K} is asked everywhere (1 / K); more means the loop over n asked some, less than 1
    # that it skipped some
    assert 1 / out["K"] < out["needed_share_of_plus_queries"] < 1
    assert out["reward_max_abs_diff"] < 1e-9 and out["partners_differ"] == 0
    assert 0 < out["g_positive_share"] < 1  # the rollouts have coordination events and misses


@pytest.mark.slow
def test_the_method_cost_benchmark_prints_every_ratio():
    """benchmarks/method_cost.py --quick: one JSON line with each learned method's iteration over
    D++'s and D++'s over its rollout, every figure a positive number measured in that run."""
    figures = _one_json_line("benchmarks/method_cost.py")
    for method in ("egr_sparse", "egr_local_eq4", "egr_team_botorch", "nn"):
        ratio = figures[f"{method}_over_dpp"]
        assert ratio > 0
        mean = figures[f"{method}_mean_s_per_it"]
        assert ratio == pytest.approx(mean / figures["dpp_s_per_it"], rel=0.02, abs=0.01)
    rollout = figures["dpp_s_per_it"] / figures["rollout_s"]
    assert figures["dpp_over_rollout"] == pytest.approx(rollout, rel=0.02, abs=0.01)
    assert figures["dpp_over_rollout"] > 1  # training does more than its rollout


@pytest.mark.slow
def test_the_heap_benchmark_times_both_settings_in_fresh_processes():
    """benchmarks/heap_cost.py --quick: each method with trainer.keep_heap and without, each in
    its own process (here beside another training process), and their ratios from those
    times."""
    figures = _one_json_line("benchmarks/heap_cost.py", "--beside", "dpp")
    assert figures["beside"] == "dpp"
    for method in ("dpp", "egr_sparse"):
        kept, default = figures[f"{method}_s_per_it"], figures[f"{method}_default_s_per_it"]
        assert kept > 0 and default > 0
        assert figures[f"{method}_kept_over_default"] == pytest.approx(kept / default, rel=0.01)
    total = sum(figures[f"{m}_s_per_it"] for m in ("dpp", "egr_sparse"))
    default = sum(figures[f"{m}_default_s_per_it"] for m in ("dpp", "egr_sparse"))
    assert figures["all_kept_over_default"] == pytest.approx(total / default, rel=0.01)


def _benchmark(name: str):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[2] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_profile_estimate_expands_grids_and_schedules_as_reproduce_runs_them():
    """profile_cost: a sweep's grid as Hydra expands it (the last axis fastest, list values
    kept), the seed axis of the profile's seeds, and list scheduling on the workers."""
    pc = _benchmark("profile_cost")
    assert pc.split_override("method=a,b") == ["method=a", "method=b"]
    assert pc.split_override("trainer.posterior_maps=[1,2]") == ["trainer.posterior_maps=[1,2]"]
    profile = {"seeds": 3, "sweeps": {}}
    sweep = {"seeds": 3, "overrides": ["experiment=x", "env.layout.coupling=9,2", "method=a,b"]}
    jobs = pc.sweep_jobs(profile, sweep)
    assert [label for label, _ in jobs] == [
        "env.layout.coupling=9 method=a",
        "env.layout.coupling=9 method=b",
        "env.layout.coupling=2 method=a",
        "env.layout.coupling=2 method=b",
    ]
    assert jobs[1][1][-4:] == [
        "env.layout.coupling=9",
        "method=b",
        "trainer.seed=0",
        "trainer.seed_batch=3",
    ]
    # two workers: 5 | 1 + 1 + 2, then 3 waits for the first free one (at 4): 7
    assert pc.makespan([5, 1, 1, 2, 3], 2) == 7
    assert pc.makespan([5, 1, 1, 2, 3], 1) == 12


@pytest.mark.slow
def test_the_profile_estimate_times_a_sweep_of_the_quick_profile(capsys, monkeypatch):
    pc = _benchmark("profile_cost")
    monkeypatch.setattr(
        sys, "argv", ["profile_cost.py", "--profile", "quick", "--only", "uniform_tight", "--jobs"]
    )
    pc.main()
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1
    out = json.loads(lines[0])
    assert set(out["s_per_it"]) == {f"uniform_tight: method={m}" for m in ("dpp", "d", "g")}
    assert out["uniform_tight_core_s"] >= out["uniform_tight_wall_s"] > 0
    assert out["core_s"] == out["uniform_tight_core_s"]


def test_the_late_iteration_benchmark_resumes_a_runs_checkpoints(tmp_path, capsys, monkeypatch):
    """late_iteration: a seed-axis team GP run's checkpoints resumed in a copy (the run itself
    untouched), its next iterations timed and the team posterior's sums counted."""
    from egr_gp.training.api import train

    run = tmp_path / "run"
    overrides = [
        "experiment=none",
        "env.n_rovers=4",
        "env.episode_length=4",
        "env.layout.n_pois=2",
        "trainer.iterations=2",
        "trainer.batch_size=2",
        "trainer.seed_batch=2",
        "trainer.progress=false",
        "trainer.figures=false",
        "trainer.posterior_maps=[]",
        "method=egr_team_botorch",
        "reward.plus_queries=needed",
    ]
    train(overrides, run)
    before = {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()}
    lt = _benchmark("late_iteration")
    argv = ["late_iteration.py", str(run), "--iterations", "1", "--set", "trainer.keep_heap=false"]
    monkeypatch.setattr(sys, "argv", argv)
    lt.main()
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["from_iteration"] == 2 and out["seeds"] == 2 and out["s_per_it"] > 0
    assert "trainer.seed_batch=2" in out["overrides"]
    assert out["overrides"][-1] == "trainer.keep_heap=false"  # after the run's own
    assert out["swapped_queries"] > 0 and out["changed_queries"] == 0  # a count map's path
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()} == before


def test_the_posterior_map_benchmark_times_each_model(capsys):
    """benchmarks/posterior_map_cost.py --quick: one map per model, each timed and finite."""
    module = _benchmark("posterior_map_cost")
    out = module.main(["--quick", "--reps", "1"])
    assert json.loads(capsys.readouterr().out.strip()) == out
    for name in ("sparse_position_count", "sparse_poi_relative", "team_poi_relative"):
        assert out[f"{name}_s"] > 0
        assert out[f"{name}_per_10_seed_job_s"] == round(40 * out[f"{name}_s"], 2)
