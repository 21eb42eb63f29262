"""Training iterations per second at the paper's uniform scale; prints one JSON line.

10 rovers, 18 POIs, coupling 3, B = 32 episodes of T = 50 steps per iteration, for each reward:
G, D++ with the functional form (oracle), the neural baseline, EGR with the sparse GP (64
inducing points) and EGR with the exact GP (window of 1000). Each figure is the median
per-iteration time of ``--iterations`` iterations after one warm-up iteration (hyperparameter
refits every 10 iterations are included when they fall in the timed window). ``egr_*_over_dpp``
is the ratio of iteration times in this run. Usage: ``python benchmarks/train_throughput.py``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time

import torch

from egr_gp.config import Config, ModelConfig, RewardConfig, TrainerConfig
from egr_gp.trainer import Trainer

CASES = {
    "g": ("g", "sparse"),
    "dpp": ("dpp", "sparse"),
    "nn": ("nn", "sparse"),
    "egr_sparse": ("egr", "sparse"),
    "egr_exact": ("egr", "exact"),
}


def iteration_time(reward: str, model: str, iterations: int) -> float:
    cfg = Config(
        reward=RewardConfig(kind=reward),
        model=ModelConfig(kind=model),
        trainer=TrainerConfig(iterations=iterations + 1, batch_size=32, progress=False),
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
    return statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--iterations", type=int, default=5)
    args = p.parse_args()
    out: dict[str, object] = {
        "benchmark": "train_throughput",
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "n_rovers": 10,
        "n_pois": 18,
        "batch_size": 32,
        "episode_length": 50,
    }
    seconds = {}
    for name, (reward, model) in CASES.items():
        seconds[name] = iteration_time(reward, model, args.iterations)
        out[f"{name}_it_per_s"] = round(1 / seconds[name], 3)
        out[f"{name}_s_per_it"] = round(seconds[name], 4)
    out["egr_sparse_over_dpp"] = round(seconds["egr_sparse"] / seconds["dpp"], 2)
    out["egr_exact_over_dpp"] = round(seconds["egr_exact"] / seconds["dpp"], 2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
