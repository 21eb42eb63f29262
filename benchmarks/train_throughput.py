"""Training iterations per second at the paper's uniform scale; prints one JSON line.

10 rovers, 18 POIs, coupling 3, B = 32 episodes of T = 50 steps per iteration, for each reward: G,
D++ with the functional form (oracle), the neural baseline, EGR with the sparse GP (64 inducing
points; ``egr_sparse_needed`` with ``reward.plus_queries=needed``, the model asked only what
Algorithm 1 reads) and EGR with the exact GP (window of 1000), with the trainer's defaults. After
one warm-up iteration, ``--iterations`` (20) iterations are timed: ``*_s_per_it`` is their median
(a steady iteration), ``*_mean_s_per_it`` their mean, which includes the scheduled hyperparameter
refits (every 10 iterations) amortised. ``egr_*_over_dpp`` compares medians,
``egr_*_mean_over_dpp`` means, all in this run. ``*_diagnostics_over_plain``: the mean iteration
with ``trainer.diagnostics=true`` (the counterfactual-fidelity metrics) over the mean without, per
reward (the goal: at most 1.5).

The seed axis: ``seeds10_<reward>_batched_s`` is the wall time of ``egr-train
trainer.seed=0 trainer.seed_batch=10 trainer.threads=2`` (10 seeds in one process on both cores),
``seeds10_<reward>_separate_s`` that of the same 10 seeds as separate runs, ``egr-train -m
hydra/launcher=local hydra.launcher.n_jobs=2 trainer.seed=range(0,10) trainer.threads=1`` (two
workers, as the reproduction ran them), both whole commands (``--seed-iterations`` iterations each,
default 30, the world above, checkpoints every 10), for D++ and EGR with the sparse GP;
``seeds10_batched_over_separate_<reward>`` their ratio, ``seeds10_batched_over_separate`` the
larger of D++'s and EGR's (goal at most 0.25; ``egr_sparse_needed``'s is reported beside).

Usage: ``python benchmarks/train_throughput.py`` (``--quick``: a few iterations of each, for the
smoke test).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import torch

from egr_gp.models import model_spec
from egr_gp.training.config import Config, RewardConfig, TrainerConfig
from egr_gp.training.trainer import Trainer

CASES = {  # reward kind, model kind (None: the reward reads no model)
    "g": ("g", None),
    "dpp": ("dpp", None),
    "nn": ("nn", None),
    "egr_sparse": ("egr", "sparse"),
    "egr_sparse_needed": ("egr", "sparse"),  # reward.plus_queries=needed
    "egr_exact": ("egr", "exact"),
}
# cases whose model answers only the z_{+n} Algorithm 1 reads (no diagnostics: they need all)
NEEDED = {"egr_sparse_needed"}


def iteration_times(
    reward: str, model: str | None, iterations: int, diagnostics=False, plus_queries="stones"
) -> list[float]:
    cfg = Config(
        reward=RewardConfig(kind=reward, plus_queries=plus_queries),
        model=model_spec(model).config() if model else None,
        trainer=TrainerConfig(
            iterations=iterations + 1, batch_size=32, progress=False, diagnostics=diagnostics
        ),
    )
    with tempfile.TemporaryDirectory() as out:
        trainer = Trainer(cfg, out)
        trainer.iteration()  # warm-up
        trainer.iteration_index += 1
        times = []
        for _ in range(iterations):
            t0 = time.perf_counter()
            trainer.iteration()
            times.append(time.perf_counter() - t0)
            trainer.iteration_index += 1
    return times


SEED_AXIS = {
    "dpp": ["method=dpp"],
    "egr_sparse": ["method=egr_sparse"],
    "egr_sparse_needed": ["method=egr_sparse", "reward.plus_queries=needed"],
}
WORLD = [
    "experiment=none",  # the schema's world: T = 50
    "env.n_rovers=10",
    "env.layout.n_pois=18",
    "env.episode_length=50",
    "trainer.batch_size=32",
    "trainer.progress=false",
    "trainer.posterior_maps=[]",
]


def seed_axis_wall(method: list[str], seeds: int, iterations: int, batched: bool) -> float:
    """Wall seconds of ``seeds`` seeds of ``method`` by the command line, as one process
    (the seed axis, both cores) or as separate runs on two workers."""
    common = [*WORLD, *method, f"trainer.iterations={iterations}"]
    with tempfile.TemporaryDirectory() as out:
        if batched:
            args = [*common, "trainer.seed=0", f"trainer.seed_batch={seeds}", "trainer.threads=2"]
            args.append(f"hydra.run.dir={out}/run")
        else:
            args = ["-m", "hydra/launcher=local", "hydra.launcher.n_jobs=2", *common]
            args += [f"trainer.seed=range(0,{seeds})", "trainer.threads=1"]
            args.append(f"hydra.sweep.dir={out}/sweep")
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "egr_gp.training.cli", *args],
            check=True,
            stdout=subprocess.DEVNULL,
            env={**os.environ, "HYDRA_FULL_ERROR": "1"},
        )
        return time.perf_counter() - start


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--iterations", type=int, default=20)
    p.add_argument("--seed-iterations", type=int, default=30)
    p.add_argument("--quick", action="store_true", help="a few iterations of everything")
    args = p.parse_args()
    if args.quick:
        args.iterations, args.seed_iterations = 2, 2
    out: dict[str, object] = {
        "benchmark": "train_throughput",
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "n_rovers": 10,
        "n_pois": 18,
        "batch_size": 32,
        "episode_length": 50,
    }
    median, mean = {}, {}
    for name, (reward, model) in CASES.items():
        iters = (
            args.iterations if model == "sparse" or reward != "egr" else min(args.iterations, 10)
        )
        times = iteration_times(
            reward, model, iters, plus_queries="needed" if name in NEEDED else "stones"
        )
        median[name], mean[name] = statistics.median(times), statistics.fmean(times)
        out[f"{name}_it_per_s"] = round(1 / median[name], 3)
        out[f"{name}_s_per_it"] = round(median[name], 4)
        out[f"{name}_mean_s_per_it"] = round(mean[name], 4)
    for name in ("egr_sparse", "egr_sparse_needed", "egr_exact"):
        out[f"{name}_over_dpp"] = round(median[name] / median["dpp"], 2)
        out[f"{name}_mean_over_dpp"] = round(mean[name] / mean["dpp"], 2)
    for name, (reward, model) in CASES.items():
        if name in NEEDED:
            continue
        iters = min(args.iterations, 10) if name == "egr_exact" else args.iterations
        plain = statistics.fmean(iteration_times(reward, model, iters))  # same order as with
        diag = statistics.fmean(iteration_times(reward, model, iters, diagnostics=True))
        out[f"{name}_diagnostics_s_per_it"] = round(diag, 4)
        out[f"{name}_diagnostics_over_plain"] = round(diag / plain, 2)
    ratios = []
    for name, method in SEED_AXIS.items():
        seeds = 2 if args.quick else 10
        separate = seed_axis_wall(method, seeds, args.seed_iterations, batched=False)
        batched = seed_axis_wall(method, seeds, args.seed_iterations, batched=True)
        out[f"seeds10_{name}_separate_s"] = round(separate, 2)
        out[f"seeds10_{name}_batched_s"] = round(batched, 2)
        out[f"seeds10_batched_over_separate_{name}"] = round(batched / separate, 3)
        if name not in NEEDED:
            ratios.append(batched / separate)
    out["seeds10_batched_over_separate"] = round(max(ratios), 3)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
