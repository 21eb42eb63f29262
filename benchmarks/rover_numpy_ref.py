# A plain vectorised numpy rover step of one world, kept unchanged as the reference the B = 1 step
# is measured against, in the same run, by benchmarks/env_throughput.py.
#!/usr/bin/env python
"""'Classic' single-environment (B=1) rover-domain step, for a reference point.

One step = for every rover: apply (dx,dy) in [-1,1]^2, clip to world; then for every rover
compute the 8-dim state (4 POI-quadrant densities sum(V/d), 4 rover-quadrant densities
sum(1/d)); then global reward G = sum of V_j over POIs that have >= coupling rovers
within obs_radius at once.

Implementations (--impl):
  loop    per-rover Python loop, numpy vector ops over POIs/rovers inside (the usual
          "naive numpy" code)
  scalar  fully scalar nested Python loops with math (how many original rover-domain
          codes are written)
  vec     single-env fully vectorised numpy (no Python loop over rovers), for contrast
Prints one JSON line with agent_steps_per_s (= rovers * steps / s, median of repeats).
"""
import argparse
import json
import math
import statistics
import time

import numpy as np


def quadrant(dx, dy):
    return int((math.atan2(dy, dx) % (2 * math.pi)) // (math.pi / 2)) % 4


def step_loop(rpos, ppos, pval, act, world, obs_r, coupling, min_d=0.01):
    n = rpos.shape[0]
    for i in range(n):  # move
        rpos[i] = np.clip(rpos[i] + np.clip(act[i], -1, 1), 0.0, world)
    states = np.zeros((n, 8))
    for i in range(n):  # sense
        d = ppos - rpos[i]
        dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), min_d)
        q = ((np.arctan2(d[:, 1], d[:, 0]) % (2 * np.pi)) // (np.pi / 2)).astype(int) % 4
        np.add.at(states[i], q, pval / dist)
        d = np.delete(rpos, i, axis=0) - rpos[i]
        dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), min_d)
        q = ((np.arctan2(d[:, 1], d[:, 0]) % (2 * np.pi)) // (np.pi / 2)).astype(int) % 4
        np.add.at(states[i], 4 + q, 1.0 / dist)
    G = 0.0
    for j in range(ppos.shape[0]):  # global reward
        d = np.hypot(*(rpos - ppos[j]).T)
        if np.count_nonzero(d < obs_r) >= coupling:
            G += pval[j]
    return states, G


def step_scalar(rpos, ppos, pval, act, world, obs_r, coupling, min_d=0.01):
    n, m = len(rpos), len(ppos)
    for i in range(n):
        rpos[i][0] = min(max(rpos[i][0] + max(-1.0, min(1.0, act[i][0])), 0.0), world)
        rpos[i][1] = min(max(rpos[i][1] + max(-1.0, min(1.0, act[i][1])), 0.0), world)
    states = [[0.0] * 8 for _ in range(n)]
    for i in range(n):
        xi, yi = rpos[i]
        for j in range(m):
            dx, dy = ppos[j][0] - xi, ppos[j][1] - yi
            states[i][quadrant(dx, dy)] += pval[j] / max(math.hypot(dx, dy), min_d)
        for k in range(n):
            if k != i:
                dx, dy = rpos[k][0] - xi, rpos[k][1] - yi
                states[i][4 + quadrant(dx, dy)] += 1.0 / max(math.hypot(dx, dy), min_d)
    G = 0.0
    for j in range(m):
        cnt = 0
        for i in range(n):
            if math.hypot(rpos[i][0] - ppos[j][0], rpos[i][1] - ppos[j][1]) < obs_r:
                cnt += 1
        if cnt >= coupling:
            G += pval[j]
    return states, G


def step_vec(rpos, ppos, pval, act, world, obs_r, coupling, min_d=0.01):
    n = rpos.shape[0]
    rpos[:] = np.clip(rpos + np.clip(act, -1, 1), 0.0, world)
    states = np.zeros((n, 8))
    d = ppos[None] - rpos[:, None]  # n,m,2
    dist = np.maximum(np.hypot(d[..., 0], d[..., 1]), min_d)
    q = ((np.arctan2(d[..., 1], d[..., 0]) % (2 * np.pi)) // (np.pi / 2)).astype(int) % 4
    np.add.at(states, (np.repeat(np.arange(n), d.shape[1]), q.ravel()), (pval[None] / dist).ravel())
    d = rpos[None] - rpos[:, None]  # n,n,2
    dist = np.maximum(np.hypot(d[..., 0], d[..., 1]), min_d)
    q = ((np.arctan2(d[..., 1], d[..., 0]) % (2 * np.pi)) // (np.pi / 2)).astype(int) % 4
    w = (1.0 / dist) * (1 - np.eye(n))
    np.add.at(states, (np.repeat(np.arange(n), n), 4 + q.ravel()), w.ravel())
    close = np.hypot(*(rpos[:, None] - ppos[None]).transpose(2, 0, 1)) < obs_r  # n,m
    G = float(pval[close.sum(0) >= coupling].sum())
    return states, G


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--impl", default="loop", choices=["loop", "scalar", "vec"])
    p.add_argument("--rovers", type=int, default=10)
    p.add_argument("--pois", type=int, default=18)
    p.add_argument("--coupling", type=int, default=3)
    p.add_argument("--world", type=float, default=30.0)
    p.add_argument("--obs-radius", type=float, default=4.0)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    rng = np.random.default_rng(a.seed)
    rpos = rng.uniform(0, a.world, (a.rovers, 2))
    ppos = rng.uniform(0, a.world, (a.pois, 2))
    pval = rng.uniform(1, 10, a.pois)
    acts = rng.uniform(-1, 1, (a.steps, a.rovers, 2))
    f = {"loop": step_loop, "scalar": step_scalar, "vec": step_vec}[a.impl]
    if a.impl == "scalar":
        rpos, ppos, pval, acts = rpos.tolist(), ppos.tolist(), pval.tolist(), acts.tolist()
    # cross-check the three implementations agree on one step
    r0 = np.array(rpos, dtype=float)
    outs = [g(r0.copy(), np.array(ppos), np.array(pval), np.array(acts[0]), a.world,
              a.obs_radius, a.coupling) for g in (step_loop, step_vec)]
    outs.append(step_scalar(r0.tolist(), np.array(ppos).tolist(), list(pval), np.array(acts[0]).tolist(),
                            a.world, a.obs_radius, a.coupling))
    assert all(np.allclose(np.array(o[0]), outs[0][0]) and abs(o[1] - outs[0][1]) < 1e-9 for o in outs)
    for t in range(min(50, a.steps)):  # warmup
        f(rpos, ppos, pval, acts[t], a.world, a.obs_radius, a.coupling)
    times, cpus = [], []
    for _ in range(a.repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        for t in range(a.steps):
            f(rpos, ppos, pval, acts[t], a.world, a.obs_radius, a.coupling)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    med = statistics.median(times)
    print(json.dumps({"impl": a.impl, "agent_steps_per_s": a.rovers * a.steps / med,
                      "env_steps_per_s": a.steps / med, "sec_per_step": med / a.steps,
                      "agent_steps_per_cpu_s": a.rovers * a.steps / statistics.median(cpus),
                      "cpu_over_wall": [round(c / w, 3) for c, w in zip(cpus, times)],
                      "rovers": a.rovers, "pois": a.pois, "coupling": a.coupling,
                      "run_times_s": [round(x, 4) for x in times], "numpy": np.__version__}))


if __name__ == "__main__":
    main()
