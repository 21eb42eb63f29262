"""What a reproduction profile would cost: times the first iterations of every job of a profile
(``paper/profiles/<name>.yaml``) and schedules the jobs as ``python -m paper.reproduce`` runs
them; prints one JSON line.

Each sweep's grid is expanded as Hydra expands it (every ``key=a,b,c`` override is a sweep
axis), each job composed as the profile composes it (the profile's overrides, the sweep's, the
seed axis of ``seeds`` seeds) and run in a scratch directory: one warm-up iteration, then
``--iterations`` timed ones. A job's estimate is its mean timed iteration times its
``trainer.iterations``. The sweeps run one after the other, each on ``n_jobs`` workers that take
the jobs in the grid's order (joblib's), so the profile's wall time is the sum of the sweeps'
makespans under that list scheduling.

This is an estimate from the start of training: an iteration's cost moves as the rovers learn
(how many ``z_{+n}`` Algorithm 1 still asks, how many terms a team counterfactual changes),
refits are not in the first iterations, and each job is timed alone while the profile runs
``n_jobs`` side by side (they share the memory bandwidth). ``benchmarks/late_iteration.py``
times an iteration late in a run.

Figures: ``core_s`` (the jobs' estimates summed), ``wall_min`` (the schedule's), and per sweep
``<sweep>_core_s`` / ``<sweep>_wall_s``; ``--jobs`` adds every job's seconds per iteration.

Usage: ``python benchmarks/profile_cost.py [--profile paper] [--only SWEEP ...]
[--iterations 2] [--jobs]`` (the paper profile: about 3 minutes).
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # paper/ beside egr_gp/

from egr_gp.training.trainer import Trainer  # noqa: E402
from paper.configs import compose  # noqa: E402
from paper.reproduce import load_profile  # noqa: E402

QUIET = ["trainer.progress=false", "trainer.posterior_maps=[]"]


def split_override(item: str) -> list[str]:
    """``key=a,b`` -> ``[key=a, key=b]`` (a list value ``[...]`` or a plain one: itself)."""
    key, _, value = item.partition("=")
    if not _ or value.startswith("[") or "," not in value:
        return [item]
    return [f"{key}={v}" for v in value.split(",")]


def sweep_jobs(profile: dict, sweep: dict) -> list[tuple[str, list[str]]]:
    """Every job of one sweep as ``(label, overrides)``, in the grid's order (the last axis
    fastest); the label names the job's value on each swept axis."""
    seeds = sweep.get("seeds", profile["seeds"])
    fixed = QUIET  # the profile's common overrides are merged into each sweep's
    axes = [split_override(x) for x in sweep["overrides"]]
    seed_axis = [f"trainer.seed={sweep.get('first_seed', 0)}", f"trainer.seed_batch={seeds}"]
    jobs = []
    for combo in itertools.product(*axes):
        label = " ".join(x for x, axis in zip(combo, axes, strict=True) if len(axis) > 1)
        jobs.append((label, [*fixed, *combo, *seed_axis]))
    return jobs


def job_seconds(overrides: list[str], iterations: int) -> tuple[float, int]:
    """``(mean seconds per timed iteration, the job's trainer.iterations)``."""
    _, config = compose(overrides)
    with tempfile.TemporaryDirectory() as out:
        trainer = Trainer(config, out)
        trainer.iteration()  # warm-up
        trainer.iteration_index += 1
        times = []
        for _ in range(iterations):
            start = time.perf_counter()
            trainer.iteration()
            times.append(time.perf_counter() - start)
            trainer.iteration_index += 1
    return statistics.fmean(times), config.trainer.iterations


def makespan(durations: list[float], workers: int) -> float:
    """The wall time of jobs taken in order by ``workers`` workers (each job to the first free)."""
    free = [0.0] * max(workers, 1)
    for d in durations:
        heapq.heappush(free, heapq.heappop(free) + d)
    return max(free)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--profile", default="paper", help="a profile name or YAML path")
    p.add_argument("--only", nargs="+", metavar="SWEEP", help="these sweeps only")
    p.add_argument("--iterations", type=int, default=2, help="timed iterations per job")
    p.add_argument("--jobs", action="store_true", help="every job's s per iteration too")
    args = p.parse_args()
    if args.iterations < 1:
        p.error(f"--iterations must be >= 1, got {args.iterations}")
    profile = load_profile(args.profile)
    sweeps = profile["sweeps"]
    names = args.only or list(sweeps)
    unknown = [n for n in names if n not in sweeps]
    if unknown:
        p.error(f"--only: no sweep {unknown} in profile {args.profile} (it has {list(sweeps)})")
    torch.set_num_threads(1)
    workers = int(profile.get("n_jobs", 1))
    out: dict[str, object] = {"benchmark": "profile_cost", "profile": args.profile}
    start, total_core, total_wall, per_job = time.perf_counter(), 0.0, 0.0, {}
    for name in names:
        durations = []
        for label, overrides in sweep_jobs(profile, sweeps[name]):
            s_per_it, iterations = job_seconds(overrides, args.iterations)
            durations.append(s_per_it * iterations)
            per_job[f"{name}: {label}"] = round(s_per_it, 3)
        out[f"{name}_core_s"] = round(sum(durations), 1)
        out[f"{name}_wall_s"] = round(makespan(durations, workers), 1)
        total_core += sum(durations)
        total_wall += makespan(durations, workers)
    out.update(
        core_s=round(total_core, 1),
        wall_min=round(total_wall / 60, 1),
        workers=workers,
        timed_iterations=args.iterations,
        measured_s=round(time.perf_counter() - start),
        torch=torch.__version__,
    )
    if args.jobs:
        out["s_per_it"] = per_job
    print(json.dumps(out))


if __name__ == "__main__":
    main()
