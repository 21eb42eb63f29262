"""Throughput of the batched rover domain; prints one JSON line of figures.

* ``agent_steps_per_s_B{1,64,1024}``: agent-steps per second of ``RoverEnv.step`` (sensors and G
  included) with N = 10 rovers and P = 18 POIs (the paper's uniform setup, coupling 3).
* ``dpp_over_step_B1024``: time of the all-rovers, all-n per-step D++ (``step_dpp_rewards``,
  n = 1 .. N-1, argument checks included) relative to one ``step`` at B = 1024, both timed in
  the same run, interleaved; also at coupling 9, the worst case of the closed form.

Each figure is the median over repeats. Usage: ``python benchmarks/env_throughput.py [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import torch

from egr_gp import rewards
from egr_gp.env import RoverEnv, RoverEnvConfig
from egr_gp.layouts import UniformLayoutConfig

N_ROVERS, N_POIS = 10, 18


def median_time(fn, repeats: int, inner: int) -> float:
    """Median over ``repeats`` of the mean wall time of ``inner`` calls of ``fn``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return statistics.median(times)


def make_env(batch: int, coupling: int = 3) -> RoverEnv:
    cfg = RoverEnvConfig(
        n_rovers=N_ROVERS,
        episode_length=10_000,
        layout=UniformLayoutConfig(n_pois=N_POIS, coupling=coupling),
    )
    env = RoverEnv(cfg, batch_size=batch)
    env.reset(seed=0)
    return env


def step_time(batch: int, repeats: int, inner: int, coupling: int = 3) -> tuple[float, RoverEnv]:
    env = make_env(batch, coupling)
    gen = torch.Generator().manual_seed(0)
    actions = [2 * torch.rand(batch, N_ROVERS, 2, generator=gen) - 1 for _ in range(8)]
    k = [0]

    def one_step():
        if env.t >= env.config.episode_length:
            env.reset()
        env.step(actions[k[0] % 8])
        k[0] += 1

    median_time(one_step, 2, inner)  # warm-up
    return median_time(one_step, repeats, inner), env


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    args = p.parse_args()
    repeats = 3 if args.quick else 9
    out: dict[str, object] = {
        "benchmark": "env_throughput",
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "cpu": platform.processor() or platform.machine(),
        "n_rovers": N_ROVERS,
        "n_pois": N_POIS,
    }
    for batch, inner in ((1, 2000), (64, 300), (1024, 40)):
        t, _ = step_time(batch, repeats, inner // (4 if args.quick else 1))
        out[f"step_us_B{batch}"] = round(t * 1e6, 1)
        out[f"agent_steps_per_s_B{batch}"] = round(batch * N_ROVERS / t)
    for coupling in (3, 9):
        env = make_env(1024, coupling)
        gen = torch.Generator().manual_seed(1)
        for _ in range(25):
            env.step(2 * torch.rand(1024, N_ROVERS, 2, generator=gen) - 1)
        pos = env.positions.clone()
        poi_args = (env.pois, env.values, env.radius, env.coupling)
        actions = 2 * torch.rand(1024, N_ROVERS, 2, generator=gen) - 1
        step_times, dpp_times = [], []
        for _ in range(repeats):  # interleaved, so both see the same machine load
            if env.t + 10 > env.config.episode_length:
                env.reset()
            step_times.append(median_time(lambda: env.step(actions), 1, 10))
            dpp_times.append(
                median_time(lambda: rewards.step_dpp_rewards(pos, *poi_args, N_ROVERS - 1), 1, 10)
            )
        ts, td = statistics.median(step_times), statistics.median(dpp_times)
        out[f"dpp_ms_B1024_c{coupling}"] = round(td * 1e3, 3)
        out[f"step_ms_B1024_c{coupling}"] = round(ts * 1e3, 3)
        out[f"dpp_over_step_B1024_c{coupling}"] = round(td / ts, 2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
