"""Throughput of the batched rover domain; prints one JSON line of figures.

* ``agent_steps_per_s_B{1,64,1024}``: agent-steps per second of ``RoverEnv.step`` (sensors and G
  included) with N = 10 rovers and P = 18 POIs (the paper's uniform setup, coupling 3).
* ``numpy_ref_agent_steps_per_s`` and ``B1_over_numpy_ref``: the vectorised numpy single-world
  step of ``benchmarks/rover_numpy_ref.py`` (``--impl vec``, N = 10, P = 18, coupling 3; its G is
  the simpler binary cover), timed interleaved with the B = 1 step in this run, and the ratio.
  ``agent_steps_per_s_B1_dense``: B = 1 with every POI observed at every step (our worst case).
* ``dpp_over_step_B1024_c3``: time of the all-rovers, all-n per-step D++ (``step_dpp_rewards``,
  n = 1 .. N-1, argument checks included) relative to one ``step`` at B = 1024, both timed in
  the same run, interleaved. Random rovers observe few POIs, and both the step and D++ skip
  POIs nobody can observe, so two harder cases are reported too: ``_c9`` (coupling 9, the
  largest closed-form work per POI) and ``_dense`` (coupling 1 and radius 40: every POI is
  observed at every step, the worst case of both).

Each figure is the median over repeats. Usage: ``python benchmarks/env_throughput.py [--quick]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from egr_gp.domain import rewards
from egr_gp.domain.env import RoverEnv, RoverEnvConfig
from egr_gp.domain.layouts import UniformLayoutConfig

N_ROVERS, N_POIS = 10, 18
# scenario: (coupling, radius low, radius high)
SCENARIOS = {"c3": (3, 2.0, 5.0), "c9": (9, 2.0, 5.0), "dense": (1, 40.0, 40.0)}


EPISODE = 50  # the paper-scale episode length; resets happen between timed episodes


def median_time(fn, repeats: int, inner: int, setup=None) -> float:
    """Median over ``repeats`` of the mean wall time of ``inner`` calls of ``fn``."""
    times = []
    for _ in range(repeats):
        if setup is not None:
            setup()
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return statistics.median(times)


def make_env(batch: int, scenario: str = "c3") -> RoverEnv:
    coupling, r_lo, r_hi = SCENARIOS[scenario]
    cfg = RoverEnvConfig(
        n_rovers=N_ROVERS,
        episode_length=EPISODE,
        layout=UniformLayoutConfig(n_pois=N_POIS, coupling=coupling, radius_range=[r_lo, r_hi]),
    )
    env = RoverEnv(cfg, batch_size=batch)
    env.reset(seed=0)
    return env


def step_time(batch: int, episodes: int, scenario: str = "c3") -> float:
    """Median per-step time over whole episodes (``reset`` is outside the timed region)."""
    env = make_env(batch, scenario)
    gen = torch.Generator().manual_seed(0)
    actions = [2 * torch.rand(batch, N_ROVERS, 2, generator=gen) - 1 for _ in range(EPISODE)]
    k = iter(range(10**9))

    def one_step():
        env.step(actions[next(k) % EPISODE])

    median_time(one_step, 2, EPISODE, setup=env.reset)  # warm-up
    return median_time(one_step, episodes, EPISODE, setup=env.reset)


def numpy_reference():
    """The vendored numpy reference module (``benchmarks/rover_numpy_ref.py``)."""
    path = Path(__file__).with_name("rover_numpy_ref.py")
    spec = importlib.util.spec_from_file_location("rover_numpy_ref", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def single_world_vs_numpy(repeats: int) -> dict[str, float]:
    """B = 1 step against the numpy reference's vectorised step, interleaved (same load)."""
    ref = numpy_reference()
    rng = np.random.default_rng(0)
    rpos = rng.uniform(0, 30.0, (N_ROVERS, 2))
    ppos = rng.uniform(0, 30.0, (N_POIS, 2))
    pval = rng.uniform(1, 10, N_POIS)
    acts_np = rng.uniform(-1, 1, (EPISODE, N_ROVERS, 2))
    envs = {"c3": make_env(1, "c3"), "dense": make_env(1, "dense")}
    gen = torch.Generator().manual_seed(0)
    actions = [2 * torch.rand(1, N_ROVERS, 2, generator=gen) - 1 for _ in range(EPISODE)]
    times: dict[str, list[float]] = {"c3": [], "dense": [], "numpy": []}
    for _ in range(repeats + 1):  # the first round warms up
        for name, env in envs.items():
            env.reset()
            t0 = time.perf_counter()
            for a in actions:
                env.step(a)
            times[name].append((time.perf_counter() - t0) / EPISODE)
        t0 = time.perf_counter()
        for t in range(EPISODE):
            ref.step_vec(rpos, ppos, pval, acts_np[t], 30.0, 4.0, 3)
        times["numpy"].append((time.perf_counter() - t0) / EPISODE)
    med = {k: statistics.median(v[1:]) for k, v in times.items()}
    return {
        "step_us_B1": round(med["c3"] * 1e6, 1),
        "agent_steps_per_s_B1": round(N_ROVERS / med["c3"]),
        "agent_steps_per_s_B1_dense": round(N_ROVERS / med["dense"]),
        "numpy_ref_agent_steps_per_s": round(N_ROVERS / med["numpy"]),
        "B1_over_numpy_ref": round(med["numpy"] / med["c3"], 2),
    }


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
    episodes = 5 if args.quick else 15
    out.update(single_world_vs_numpy(episodes * 4))
    for batch, scale in ((64, 2), (1024, 1)):
        t = step_time(batch, episodes * scale)
        out[f"step_us_B{batch}"] = round(t * 1e6, 1)
        out[f"agent_steps_per_s_B{batch}"] = round(batch * N_ROVERS / t)
    t = step_time(1024, episodes, "dense")
    out["agent_steps_per_s_B1024_dense"] = round(1024 * N_ROVERS / t)
    for scenario in SCENARIOS:
        env = make_env(1024, scenario)
        gen = torch.Generator().manual_seed(1)
        actions = 2 * torch.rand(1024, N_ROVERS, 2, generator=gen) - 1
        for _ in range(25):
            env.step(2 * torch.rand(1024, N_ROVERS, 2, generator=gen) - 1)
        pos = env.positions.clone()  # a mid-episode joint state of random rovers
        poi_args = (env.pois, env.values, env.radius, env.coupling)
        step_times, dpp_times = [], []
        for _ in range(repeats):  # interleaved, so both see the same machine load
            env.reset()
            step_times.append(median_time(lambda e=env, a=actions: e.step(a), 1, 10))
            dpp_times.append(
                median_time(
                    lambda p=pos, q=poi_args: rewards.step_dpp_rewards(p, *q, N_ROVERS - 1), 1, 10
                )
            )
        ts, td = statistics.median(step_times), statistics.median(dpp_times)
        out[f"dpp_ms_B1024_{scenario}"] = round(td * 1e3, 3)
        out[f"step_ms_B1024_{scenario}"] = round(ts * 1e3, 3)
        out[f"dpp_over_step_B1024_{scenario}"] = round(td / ts, 2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
