"""What ``model.block_bytes`` saves: the sparse GP's ``predict`` with its agents in cache-sized
blocks against all agents in one block; prints one JSON line.

The model is one coupling-9 seed of the coupling sweep's EGR runs (A = 22 rovers, M = 64
inducing inputs, D = 3 features, the trainer's query blocks of 1024), observed and fitted on
random data; it predicts ``--queries`` points per agent, the default setting and one block of
all agents (``block_bytes`` of 1 TiB) alternating ``--repeats`` times, and checks that both give
the same bits. ``--beside``: the same measurement runs in a second process on the other core
meanwhile, as the paper profile's two workers run (the machine's cache and memory shared).

Figures: ``blocked_ms`` and ``whole_ms`` (the medians of one ``predict``), ``blocked_over_whole``,
``same_bits``; with ``--beside`` the second process's own figures as ``beside_*``.

Usage: ``python benchmarks/predict_blocks.py [--queries 8192] [--repeats 5] [--beside]``
(about 20 s; ``--quick``: a small model, 2 repeats).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from egr_gp.models import SparseGPConfig, SparseGPRewardModel  # noqa: E402

WHOLE = 1 << 40  # bytes: every agent in one block


def model_of(agents: int, inducing: int, block_bytes: int) -> SparseGPRewardModel:
    """A sparse GP per agent, observed on 3 x 1600 random points (each agent its own) and refit."""
    gen = torch.Generator().manual_seed(0)
    cfg = SparseGPConfig(n_inducing=inducing, block_bytes=block_bytes, fit_steps=2)
    model = SparseGPRewardModel(agents, 3, cfg, seed=1)
    for _ in range(3):
        x = torch.rand(agents, 1600, 3, generator=gen, dtype=torch.float64)
        y = torch.sin(6 * x[..., 0]) + x[..., 1] + 0.1 * torch.randn(agents, 1600, generator=gen)
        model.observe(x, y)
    model.fit()
    return model


def measure(agents: int, inducing: int, queries: int, repeats: int) -> dict:
    torch.set_num_threads(1)
    blocked = model_of(agents, inducing, SparseGPConfig.block_bytes)
    whole = model_of(agents, inducing, WHOLE)
    x = torch.rand(agents, queries, 3, generator=torch.Generator().manual_seed(2))
    same = all(torch.equal(a, b) for a, b in zip(blocked.predict(x), whole.predict(x), strict=True))
    times: dict[str, list[float]] = {"blocked": [], "whole": []}
    for _ in range(repeats):
        for name, model in (("blocked", blocked), ("whole", whole)):
            start = time.perf_counter()
            model.predict(x)
            times[name].append(time.perf_counter() - start)
    b_ms = 1000 * statistics.median(times["blocked"])
    w_ms = 1000 * statistics.median(times["whole"])
    return {
        "blocked_ms": round(b_ms, 2),
        "whole_ms": round(w_ms, 2),
        "blocked_over_whole": round(b_ms / w_ms, 3),
        "same_bits": same,
        "agents_per_block": blocked._agent_blocks(min(queries, 1024))[0].stop,
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--queries", type=int, default=8192, help="queries per agent a predict")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--beside", action="store_true", help="a second process measuring meanwhile")
    p.add_argument("--quick", action="store_true", help="8 agents, 2048 queries, 2 repeats")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    agents, inducing = (8, 64) if args.quick else (22, 64)
    queries, repeats = (2048, 2) if args.quick else (args.queries, args.repeats)
    other = None
    if args.beside and not args.child:
        cmd = [sys.executable, __file__, "--child", "--queries", str(queries)]
        cmd += ["--repeats", str(repeats)] + (["--quick"] if args.quick else [])
        other = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    out = {"benchmark": "predict_blocks", "agents": agents, "inducing": inducing}
    out |= {"queries": queries, "repeats": repeats, **measure(agents, inducing, queries, repeats)}
    if other is not None:
        stdout, _ = other.communicate()
        if other.returncode != 0:
            raise SystemExit(f"predict_blocks: the process beside failed ({other.returncode})")
        theirs = json.loads(stdout).items()
        out |= {f"beside_{k}": v for k, v in theirs if k.endswith(("ms", "whole"))}
    out["torch"] = torch.__version__
    print(json.dumps(out))


if __name__ == "__main__":
    main()
