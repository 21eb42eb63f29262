"""Calibrating a world before a method runs on it: how often the untrained policies already
observe a POI, and how the functional form's methods end after training.

``experiment=uniform_tight`` must pose the paper's problem: its criteria (written into the
experiment's config and paper/README.md before any EGR run on it) are that the untrained policy
observes at most 0.05 POIs per episode (mean over B = 256 episodes; :func:`untrained_observations`)
and that after training D++ with the functional form ends at least 1.5x D and 1.5x G (10 seeds;
the report's calibration claims). Criterion 2 is judged with a margin by
:mod:`paper.calibrate`, which trains D++, D and G on the seeds: the LOWER end of the
bootstrap 95 % interval of each ratio must reach :data:`MIN_RATIO_LOWER_END` (a mean above it is
not enough: round 2's world passed at a mean of 1.57 on its tuning seeds and failed on the
reporting seeds, 1.23 [0.98, 1.48]).

Shapes: B episodes, P POIs.
"""

from __future__ import annotations

import dataclasses
import tempfile

from egr_gp.training.config import Config

# the criteria of a world that poses the paper's problem
MAX_UNTRAINED_POIS = 0.05
CALIBRATION_BATCH = 256
MIN_DPP_OVER_D_AND_G = 1.5
# criterion 2 with a margin, written before any run judged by it: the lower end of the bootstrap
# 95 % interval of D++ / D and of D++ / G (final scores over the seeds) must be >= this
MIN_RATIO_LOWER_END = 1.5
# the coupling sweep, written before any run it judges: at every coupling D++
# with the functional form ends with at least this many POIs observed per episode (the LOWER end
# of the 95 % t interval over seeds of each seed's mean over the last 10 % of iterations; the
# mean alone could pass on luck, so we judge the interval), and from MARGIN_FROM_COUPLING on D++ / D
# has the margin above (the lower end of its bootstrap interval >= MIN_RATIO_LOWER_END)
MIN_FINAL_POIS = 1.0
MARGIN_FROM_COUPLING = 3
# tuning seeds are these and up; seeds below are the reporting seeds (0-9)
FIRST_TUNING_SEED = 1000


def untrained_observations(cfg: Config, batch_size: int = CALIBRATION_BATCH) -> float:
    """Mean number of POIs observed per episode by the untrained policies of ``cfg`` (its seed
    draws the world and the policies, as iteration 0 of a run), over ``batch_size`` episodes."""
    from egr_gp.training.trainer import Trainer

    trainer_cfg = dataclasses.replace(cfg.trainer, batch_size=batch_size, posterior_maps=[])
    reward = dataclasses.replace(cfg.reward, kind="g", timing="instantaneous")
    run = dataclasses.replace(cfg, trainer=trainer_cfg, reward=reward)
    with tempfile.TemporaryDirectory(prefix="egr-calibration-") as out:
        batch = Trainer(run, out).rollout()
    return float((batch.poi_best > 0).sum(-1).float().mean())


def criterion_1(overrides: list[str], seeds: range) -> dict:
    """Criterion 1 of the world ``overrides`` on ``seeds``: ``{"mean", "max", "worst_seed",
    "per_seed": {seed: POIs per episode}, "holds"}``; it holds when the worst seed observes at
    most :data:`MAX_UNTRAINED_POIS` POIs per episode (:func:`untrained_observations`)."""
    rates = {}
    for seed in seeds:
        rates[seed] = untrained_observations(compose_config([*overrides, f"trainer.seed={seed}"]))
    worst = max(rates, key=rates.get)
    return {
        "mean": sum(rates.values()) / len(rates),
        "max": rates[worst],
        "worst_seed": worst,
        "per_seed": rates,
        "holds": rates[worst] <= MAX_UNTRAINED_POIS,
    }


def compose_config(overrides: list[str]) -> Config:
    """The validated :class:`Config` that ``egr-train overrides`` would run (the paper's configs
    on the search path)."""
    from paper import configs

    return configs.compose(overrides)[1]


def one_line(error: Exception) -> str:
    """A composition or validation error as one line: Hydra's first line, the options it lists
    (an unknown group option) and the first line of its cause (a wrong type)."""
    lines = [line.strip() for line in str(error).splitlines()]
    text = lines[0] if lines else type(error).__name__
    if text.startswith("Error parsing override") and len(lines) > 1:
        text += f": {lines[1]}"  # what the parser missed
    if any(line.startswith("Available options") for line in lines):
        start = next(i for i, line in enumerate(lines) if line.startswith("Available options"))
        options = []
        for line in lines[start + 1 :]:
            if not line or line.endswith(":"):
                break
            options.append(line)
        text += f" (available: {', '.join(options)})"
    cause = error.__cause__
    if cause is not None and str(cause).strip():
        text += f": {str(cause).strip().splitlines()[0]}"
    return text


def parse_seeds(spec: str) -> range:
    """The seeds of ``--seeds first-last`` (inclusive) or ``--seeds seed``, or a ValueError
    saying what is wrong with ``spec``."""
    from egr_gp.training.config import MAX_SEED

    try:
        bounds = [int(x) for x in spec.split("-")]
        first, last = bounds if len(bounds) == 2 else (*bounds, *bounds)
    except ValueError:
        raise ValueError(
            f"--seeds must be first-last or one seed, e.g. 0-9, got {spec!r}"
        ) from None
    if first > last:
        raise ValueError(f"--seeds must be first-last with first <= last, got {spec!r}")
    if not 0 <= first <= last <= MAX_SEED:
        raise ValueError(
            f"--seeds must lie in [0, 2^63 - 3] (the range of trainer.seed), got {spec!r}"
        )
    return range(first, last + 1)


def main(argv: list[str] | None = None) -> int:
    """``python -m paper.calibration [--seeds 0-9] [overrides ...]``: criterion 1 per
    seed as one JSON line (mean, max, per seed, and whether it holds). A bad argument or config
    stops it with one line naming it and exit status 2."""
    import argparse
    import json
    import sys

    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    parser = argparse.ArgumentParser(
        prog="python -m paper.calibration",
        description="untrained POIs observed per episode (B = 256) of a world, per seed",
        epilog="example: python -m paper.calibration --seeds 1000-1009 experiment=uniform_tight",
    )
    parser.add_argument(
        "--seeds", default="0-9", help="first-last, inclusive, or one seed (default 0-9)"
    )
    parser.add_argument("overrides", nargs="*", help="egr-train overrides (experiment=...)")
    args = parser.parse_args(argv)
    try:
        found = criterion_1(args.overrides, parse_seeds(args.seeds))
    except (ValueError, HydraException, OmegaConfBaseException) as e:
        print(f"{parser.prog}: error: {one_line(e)}", file=sys.stderr)
        raise SystemExit(2) from None
    print(
        json.dumps(
            {
                "overrides": args.overrides,
                "mean": found["mean"],
                "max": found["max"],
                "per_seed": found["per_seed"],
                "criterion": f"max <= {MAX_UNTRAINED_POIS}",
                "holds": found["holds"],
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
