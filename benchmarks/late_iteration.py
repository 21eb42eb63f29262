"""What a training iteration costs late in a run: resumes a run's checkpoints in a scratch copy
and times its next iterations; prints one JSON line.

A learned model's counterfactuals cost more as the rovers learn: on the coupling sweep's
coupling-9 world the team GP's rovers gather, so each ``z_{+n}`` changes more terms of its sum
(about 2 of 22 at the start, 12 by iteration 50). A benchmark from iteration 0
(``method_cost.py``) does not see that; this one starts where a run stopped.

The run directory is a seed-axis run of ``egr-train`` (``<run>/seed<k>/checkpoints/last.pt``
for each seed, its overrides in ``<run>/seed<k>/overrides.yaml``) or a single run
(``<run>/checkpoints/last.pt``). It is copied (the run is never written), composed with the
paper's configs on the search path, resumed with ``trainer.diagnostics=false`` (the timed
iterations run the training alone) and stepped ``--iterations`` times after one warm-up.

Figures: ``s_per_it`` (mean of the timed iterations), ``from_iteration`` (the checkpoint's),
and for the team GP the sums its posterior evaluates per iteration, by path: ``swapped_queries``
and ``swapped_terms_per_query`` (a count map's queries, every rover of a world-step at one shift,
and the terms each takes from the shifted states), ``changed_queries`` and
``changed_terms_per_query`` (queries through their changed terms, the path of other maps).

Usage: ``python benchmarks/late_iteration.py RUN_DIR [--iterations 2] [--set key=value ...]``
(``--set``: overrides after the run's own, e.g. ``trainer.keep_heap=false``; only settings a
checkpoint resumes under).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # paper/ beside egr_gp/

import egr_gp.models.team_posterior as tp  # noqa: E402
from egr_gp.models import team_features  # noqa: E402
from egr_gp.training.trainer import Trainer  # noqa: E402
from paper.configs import compose  # noqa: E402

QUIET = ["trainer.diagnostics=false", "trainer.progress=false", "trainer.posterior_maps=[]"]


def seed_dirs(run: Path) -> list[Path]:
    """The run's seed directories (the run itself without a seed axis)."""
    seeds = sorted(p for p in run.glob("seed*") if (p / "checkpoints" / "last.pt").is_file())
    if seeds:
        return seeds
    if (run / "checkpoints" / "last.pt").is_file():
        return [run]
    raise SystemExit(f"{run}: no checkpoints/last.pt (a run directory of egr-train expected)")


def overrides_of(run: Path, first: Path) -> list[str]:
    """The run's task overrides, with the seed axis restored and the diagnostics off."""
    items = yaml.safe_load((first / "overrides.yaml").read_text()) or []
    keep = [x for x in items if not x.split("=")[0].startswith(("trainer.diagnostics",))]
    seeds = seed_dirs(run)
    if seeds != [run]:
        first_seed = int(seeds[0].name.removeprefix("seed"))
        keep = [x for x in keep if not x.startswith(("trainer.seed=", "trainer.seed_batch="))]
        keep += [f"trainer.seed={first_seed}", f"trainer.seed_batch={len(seeds)}"]
    return [*keep, *QUIET]


class CountTerms:
    """Counts the queries and the changed (or swapped) terms the team posterior evaluates."""

    def __init__(self) -> None:
        self.counts = dict.fromkeys(("changed", "changed_terms", "swapped", "swapped_terms"), 0)
        self._at = team_features.features_at
        self._swapped = getattr(team_features, "swapped_features", None)

    def features_at(self, hypers, base, base_weights, sums, states, weights, base_of):
        g, q, j, d = states.shape
        at = base_of[..., None, None].expand(g, q, j, d)
        self.counts["changed"] += g * q
        self.counts["changed_terms"] += int((states != base.gather(1, at)).any(-1).sum())
        return self._at(hypers, base, base_weights, sums, states, weights, base_of)

    def swapped_features(self, hypers, base, alt, swap, weights, *rest):
        self.counts["swapped"] += swap.shape[:3].numel()
        self.counts["swapped_terms"] += int(swap.sum())
        return self._swapped(hypers, base, alt, swap, weights, *rest)

    def figures(self, iterations: int) -> dict[str, float]:
        c = self.counts
        return {
            "swapped_queries": round(c["swapped"] / iterations),
            "swapped_terms_per_query": round(c["swapped_terms"] / max(c["swapped"], 1), 2),
            "changed_queries": round(c["changed"] / iterations),
            "changed_terms_per_query": round(c["changed_terms"] / max(c["changed"], 1), 2),
        }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="a run directory with checkpoints")
    p.add_argument("--iterations", type=int, default=2, help="timed iterations")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="more overrides")
    args = p.parse_args()
    if args.iterations < 1:
        p.error(f"--iterations must be >= 1, got {args.iterations}")
    seeds = seed_dirs(args.run)
    overrides = [*overrides_of(args.run, seeds[0]), *args.set]
    torch.set_num_threads(1)
    _, config = compose(overrides)
    counter = CountTerms()
    tp.features_at, tp.swapped_features = counter.features_at, counter.swapped_features
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "run"
        shutil.copytree(args.run, copy, ignore=shutil.ignore_patterns("*.png", "tb", "*.pt.tmp"))
        # a single run's directory is the run; a seed axis is its parent
        trainer = Trainer(config, copy)
        names = [copy / s.relative_to(args.run) / "checkpoints" / "last.pt" for s in seeds]
        trainer.load_checkpoint(names if len(names) > 1 else names[0])
        start_at = trainer.iteration_index
        trainer.iteration()  # warm-up
        trainer.iteration_index += 1
        counter.counts = dict.fromkeys(counter.counts, 0)
        times = []
        for _ in range(args.iterations):
            start = time.perf_counter()
            trainer.iteration()
            times.append(time.perf_counter() - start)
            trainer.iteration_index += 1
    print(
        json.dumps(
            {
                "benchmark": "late_iteration",
                "run": str(args.run),
                "overrides": overrides,
                "from_iteration": start_at,
                "seeds": len(seeds),
                "iterations": args.iterations,
                "s_per_it": round(statistics.fmean(times), 3),
                **counter.figures(args.iterations),
                "torch": torch.__version__,
            }
        )
    )


if __name__ == "__main__":
    main()
