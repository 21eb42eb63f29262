"""What ``trainer.keep_heap`` saves: each method's training iteration with glibc's heap thresholds
fixed (:mod:`egr_gp.training.heap`) against the C library's adaptive defaults; prints one JSON
line.

The setting is process-wide and cannot be undone, so every measurement is a fresh process
(``method_cost.method_times``: one warm-up iteration, then ``--iterations`` timed ones, 10 seeds
on the seed axis, one thread, diagnostics off), the two settings alternating ``--repeats`` times
per method on the same world. The world is the coupling sweep's coupling-9 world
(``experiment=coupling_sweep env.layout.coupling=9``), the profile's dearest, or the calibrated
tight world with ``--world tight``; the methods are the paper profile's (D++ and the learned
rows, ``reward.plus_queries=needed``).

Figures, per method: ``<method>_s_per_it`` and ``<method>_default_s_per_it`` (the medians of the
steady iterations' means, kept and default), ``<method>_kept_over_default`` (their ratio); and
``all_kept_over_default``, the sum of the kept medians over the sum of the defaults'.

``--beside METHOD``: each measurement runs while another process trains METHOD under the same
setting on the other core, as the profile's two workers run (the machine's memory shared).

Usage: ``python benchmarks/heap_cost.py [--world c9|tight] [--repeats 2] [--iterations 3]
[--methods dpp nn ...] [--beside METHOD]`` (about 6 minutes at the defaults on 2 cores;
``--quick``: the tight world, D++ and the sparse GP, one repeat of 2 iterations).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
WORLDS = {
    "c9": ["experiment=coupling_sweep", "env.layout.coupling=9"],
    "tight": ["experiment=uniform_tight"],
}
METHODS = ("dpp", "egr_sparse", "egr_local_eq4_near", "egr_team_near", "nn")


def child(world: str, method: str, keep: bool, iterations: int) -> None:
    """One process's measurement: the steady mean seconds per iteration, as a JSON line."""
    sys.path.insert(0, str(HERE))
    from method_cost import method_times

    learned = [] if method in ("dpp", "d", "g") else ["reward.plus_queries=needed"]
    overrides = [*WORLDS[world], f"method={method}", *learned, f"trainer.keep_heap={keep}"]
    print(json.dumps(method_times(overrides, iterations)))


def _child_args(world: str, method: str, keep: bool, iterations: int) -> list[str]:
    return [sys.executable, __file__, "--child", world, method, str(keep).lower(), str(iterations)]


def measure(world: str, method: str, keep: bool, iterations: int, beside: str | None) -> float:
    """One fresh process's steady seconds per iteration; with ``beside``, while another process
    trains that method under the same setting on the other core (as the profile's two workers
    run), stopped when the measurement ends."""
    other = None
    if beside:
        other = subprocess.Popen(
            _child_args(world, beside, keep, 100 * iterations),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    try:
        done = subprocess.run(
            _child_args(world, method, keep, iterations), capture_output=True, text=True, check=True
        )
        if other is not None and other.poll() is not None:  # it must have trained throughout
            raise RuntimeError(f"--beside {beside} ended early, exit {other.returncode}")
    finally:
        if other is not None:
            other.kill()
            other.wait()
    return json.loads(done.stdout.strip().splitlines()[-1])["steady"]


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        world, method, keep, iterations = sys.argv[2:6]
        child(world, method, keep == "true", int(iterations))
        return
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--world", choices=sorted(WORLDS), default="c9")
    p.add_argument("--repeats", type=int, default=2, help="alternations per method")
    p.add_argument("--iterations", type=int, default=3, help="timed iterations a process")
    p.add_argument("--methods", nargs="+", default=list(METHODS))
    p.add_argument("--beside", metavar="METHOD", help="another process training this meanwhile")
    p.add_argument("--quick", action="store_true", help="tight world, dpp and egr_sparse, once")
    args = p.parse_args()
    if args.repeats < 1 or args.iterations < 1:
        p.error("--repeats and --iterations must be >= 1")
    if args.quick:
        args.world, args.methods, args.repeats, args.iterations = (
            "tight",
            ["dpp", "egr_sparse"],
            1,
            2,
        )
    out: dict[str, object] = {
        "benchmark": "heap_cost",
        "world": args.world,
        "repeats": args.repeats,
        "iterations": args.iterations,
        "beside": args.beside,
    }
    start = time.perf_counter()
    kept_sum = default_sum = 0.0
    for method in args.methods:
        times: dict[bool, list[float]] = {True: [], False: []}
        for _ in range(args.repeats):
            for keep in (False, True):
                times[keep].append(measure(args.world, method, keep, args.iterations, args.beside))
        kept, default = statistics.median(times[True]), statistics.median(times[False])
        kept_sum, default_sum = kept_sum + kept, default_sum + default
        out[f"{method}_s_per_it"] = round(kept, 4)
        out[f"{method}_default_s_per_it"] = round(default, 4)
        out[f"{method}_kept_over_default"] = round(kept / default, 3)
    out["all_kept_over_default"] = round(kept_sum / default_sum, 3)
    out["wall_s"] = round(time.perf_counter() - start, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
