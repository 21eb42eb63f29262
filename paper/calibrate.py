"""``python -m paper.calibrate``: judge a world candidate by both calibration criteria
and add its row to the experiment's calibration table.

* Criterion 1 (:func:`paper.calibration.criterion_1`): the untrained policies observe
  at most :data:`MAX_UNTRAINED_POIS` POIs per episode (B = 256) on the worst seed.
* Criterion 2, with a margin (:data:`CRITERION_2`, written before any run it judges): D++ (the
  functional form), D and G are trained on the seeds (one in-process
  :func:`egr_gp.training.launch.run` per method with the seed axis, ``resume=auto``, so a rerun
  reuses finished runs); a seed's final score is its mean objective over the last 10 % of
  iterations (:meth:`Run.final`); the ratios D++ / D and D++ / G of the means over seeds come
  with the report's percentile-bootstrap 95 % interval (:func:`ratio_ci`: 2000 resamples, fixed
  seed, each method's seeds resampled independently, i.e. not paired by seed). It holds only if
  the LOWER end of both intervals is >= :data:`CRITERION_2`: a mean above it is not enough.

The verdict passes iff both criteria hold. One row per (experiment, candidate, seeds) is appended
to ``paper/results/calibration/<experiment>.csv`` (:data:`COLUMNS`; an existing row is replaced only
with ``--replace``) and printed as one JSON line. Tuning seeds are 1000 and up; the reporting
seeds (below 1000) only with ``--reporting``.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import math
from pathlib import Path

import numpy as np

from egr_gp.report.runs import per_seed
from egr_gp.report.stats import BOOTSTRAP, ratio_ci
from paper import configs
from paper.calibration import (
    CALIBRATION_BATCH,
    FIRST_TUNING_SEED,
    MAX_UNTRAINED_POIS,
    MIN_RATIO_LOWER_END,
    criterion_1,
)
from paper.candidates import (
    PLAIN_NAME,
    OneLineParser,
    candidate_arguments,
    candidate_options,
    cell,
    print_row,
    read_rows,
    seed_runs,
    seed_spec,
    write_table,
)

PROG = "python -m paper.calibrate"
# criterion 2: the lower end of the 95 % interval of D++ / D and of D++ / G must reach this
CRITERION_2 = MIN_RATIO_LOWER_END
METHODS = ("dpp", "d", "g")  # D++ with the functional form, D, G (conf/method/)
AGAINST = ("d", "g")  # D++ is compared with these
# every training run of a calibration: bookkeeping only (none changes a seed's results)
TRAIN_SETTINGS = (
    "trainer.threads=2",
    "trainer.progress=false",
    "trainer.posterior_maps=[]",
    "trainer.diagnostics=false",
    "resume=auto",
)
# keys the tool sets itself, refused among the candidate's overrides
MANAGED = ("method", "reward", "resume", "trainer.seed", "trainer.seed_batch", "trainer.iterations")
MANAGED += tuple(s.split("=")[0] for s in TRAIN_SETTINGS)
CRITERIA = (
    f"1: worst seed <= {MAX_UNTRAINED_POIS:g} POIs observed per untrained episode (B = "
    f"{CALIBRATION_BATCH}); 2: lower end of the bootstrap 95 % interval ({BOOTSTRAP} resamples, "
    f"seeds resampled per method, unpaired) of D++/D and of D++/G >= {CRITERION_2:g}"
)
# the table's columns (and the JSON line's first keys)
COLUMNS = tuple(
    "experiment candidate overrides seeds seed_set iterations untrained_pois_mean "
    "untrained_pois_worst worst_seed criterion_1 dpp_final d_final g_final dpp_over_d "
    "dpp_over_d_lo dpp_over_d_hi dpp_over_g dpp_over_g_lo dpp_over_g_hi criterion_2 verdict "
    "criteria date".split()
)


class CalibrationError(ValueError):
    """A calibration that must not run (bad input) or whose runs cannot be read."""


def margin_holds(lo: float) -> bool:
    """Whether an interval whose lower end is ``lo`` clears :data:`CRITERION_2` (nan: no)."""
    return not math.isnan(lo) and lo >= CRITERION_2


def criterion_2(finals: dict[str, np.ndarray]) -> dict:
    """Criterion 2 from final scores per seed (``{"dpp", "d", "g": [S]}``): the means, each
    ratio ``dpp_over_<b>`` with its ``_lo`` and ``_hi`` (:func:`ratio_ci`) and ``holds``: both
    lower ends >= :data:`CRITERION_2`."""
    out: dict = {f"{m}_final": float(np.mean(finals[m])) for m in METHODS}
    holds = True
    for b in AGAINST:
        r, lo, hi = ratio_ci(finals["dpp"], finals[b])
        out |= {f"dpp_over_{b}": r, f"dpp_over_{b}_lo": lo, f"dpp_over_{b}_hi": hi}
        holds = holds and margin_holds(lo)
    out["holds"] = holds
    return out


def check_seeds(seeds: range, reporting: bool) -> str:
    """``"tuning"`` or ``"reporting"``: the set ``seeds`` belong to, or a CalibrationError when
    there are fewer than 2 (no interval), they mix both sets, or they are reporting seeds without
    ``reporting``."""
    spec = seed_spec(seeds)
    if len(seeds) < 2:
        raise CalibrationError(f"--seeds must name at least 2 seeds (an interval), got {spec}")
    if seeds[0] < FIRST_TUNING_SEED <= seeds[-1]:
        raise CalibrationError(
            f"--seeds {spec} mixes reporting seeds (< {FIRST_TUNING_SEED}) and tuning seeds"
        )
    if seeds[0] >= FIRST_TUNING_SEED:
        return "tuning"
    if not reporting:
        raise CalibrationError(
            f"--seeds {spec} are reporting seeds: tune on seeds >= {FIRST_TUNING_SEED}, and judge "
            "a chosen world on the reporting seeds with --reporting"
        )
    return "reporting"


def split_overrides(overrides: list[str]) -> tuple[str, list[str]]:
    """``(experiment, the candidate's other overrides)``, or a CalibrationError when there is no
    single ``experiment=<name>`` or an override sets a key the tool sets itself."""
    experiments = [o.split("=", 1)[1] for o in overrides if o.split("=", 1)[0] == "experiment"]
    if len(experiments) != 1 or not PLAIN_NAME.fullmatch(experiments[0]) or experiments == ["none"]:
        raise CalibrationError(
            "give the world as one experiment=<name> override (conf/experiment/), got "
            f"{experiments or 'none'}"
        )
    rest = [o for o in overrides if o.split("=", 1)[0] != "experiment"]
    for o in rest:
        key = o.split("=", 1)[0].lstrip("+~")
        if key in MANAGED or key.startswith("hydra"):
            hint = " (use --iterations)" if key == "trainer.iterations" else ""
            raise CalibrationError(f"override {o!r}: {key} is set by the calibration itself{hint}")
    return experiments[0], rest


def read_table(path: Path) -> list[dict]:
    """The rows of a calibration table (none if it does not exist); a CalibrationError when its
    header is not :data:`COLUMNS`."""
    return read_rows(path, COLUMNS, CalibrationError)


def _same(row: dict, key: tuple[str, str, str]) -> bool:
    return (row["experiment"], row["candidate"], row["seeds"]) == key


def check_new(path: Path, key: tuple[str, str, str], replace: bool) -> None:
    """A CalibrationError when ``path`` holds the row ``key`` (experiment, candidate, seeds)
    and ``replace`` is false."""
    if not replace and any(_same(r, key) for r in read_table(path)):
        raise CalibrationError(
            f"--table {path} already holds candidate {key[1]!r} on seeds {key[2]}: give another "
            "--name, or --replace to replace its row"
        )


def write_row(path: Path, row: dict, replace: bool) -> None:
    """Append ``row`` to the table at ``path`` (made with its header if new); with ``replace``,
    a row of the same experiment, candidate and seeds is replaced where it stands."""
    key = (row["experiment"], row["candidate"], row["seeds"])
    check_new(path, key, replace)
    cells = {k: cell(row[k]) for k in COLUMNS}
    rows = read_table(path)
    if any(_same(r, key) for r in rows):
        rows = [cells if _same(r, key) else r for r in rows]
    else:
        rows.append(cells)
    write_table(path, COLUMNS, rows)


def train_overrides(experiment, rest, method, seeds, iterations) -> list[str]:
    return [
        f"experiment={experiment}",
        *rest,
        f"method={method}",
        f"trainer.iterations={iterations}",
        f"trainer.seed={seeds[0]}",
        f"trainer.seed_batch={len(seeds)}",
        *TRAIN_SETTINGS,
    ]


def _finals(method_dir: Path, seeds: range) -> np.ndarray:
    """Final scores ``[S]`` of the finished runs of ``seeds`` under ``method_dir``."""
    return per_seed(seed_runs(method_dir, seeds, CalibrationError))


def calibrate(
    overrides: list[str],
    name: str,
    seeds: range,
    *,
    root: str | Path | None = None,
    table: str | Path | None = None,
    iterations: int | None = None,
    reporting: bool = False,
    replace: bool = False,
    say=None,
) -> dict:
    """Judge the candidate ``name`` (Hydra ``overrides``, one ``experiment=...`` among them) on
    ``seeds``; append its row to ``table`` and return it (:data:`COLUMNS`, plus ``finals``:
    ``{method: {seed: final score}}``, ``per_seed``: criterion 1's, ``root`` and ``table``).
    Every check (name, seeds, overrides, configs, the table, the run directories' plans) comes
    before any rollout; ``say``: called with a line of progress."""
    from egr_gp.training.launch import plan, run

    say = say or (lambda line: None)
    if not isinstance(name, str) or not PLAIN_NAME.fullmatch(name):
        raise CalibrationError(
            f"--name must be plain (letters, digits, '_', '.', '-'; at most 64), got {name!r}"
        )
    seed_set = check_seeds(seeds, reporting)
    experiment, rest = split_overrides(list(overrides))
    if iterations is not None and (isinstance(iterations, bool) or iterations < 1):
        raise CalibrationError(f"--iterations must be an integer >= 1, got {iterations!r}")
    world = [f"experiment={experiment}", *rest]
    _, base = configs.compose(world)
    iterations = iterations or base.trainer.iterations
    root = Path(root or Path("multirun", "calibration", experiment, name))
    table = Path(table or Path("paper", "results", "calibration", f"{experiment}.csv"))
    key = (experiment, name, seed_spec(seeds))
    check_new(table, key, replace)
    jobs = []
    for method in METHODS:
        train = train_overrides(experiment, rest, method, seeds, iterations)
        cfg, config = configs.compose(train)
        plans = []
        for k in seeds:  # what launch.run will do for each seed; refused runs stop us here
            one = dataclasses.replace(config.trainer, seed=k, seed_batch=1)
            seed_config = dataclasses.replace(config, trainer=one)
            plans.append(plan(seed_config, root / method / f"seed{k}", "auto"))
        jobs.append((method, cfg, train, set(plans) == {"finished"}))
    say(f"criterion 1 on seeds {seed_spec(seeds)}")
    c1 = criterion_1(world, seeds)
    finals = {}
    for method, cfg, train, done in jobs:
        what = "reusing the finished runs of" if done else "training"
        say(f"{what} {method}, seeds {seed_spec(seeds)}, {iterations} iterations, in {root}")
        run(cfg, root / method, train)
        finals[method] = _finals(root / method, seeds)
    c2 = criterion_2(finals)
    row = {
        "experiment": experiment,
        "candidate": name,
        "overrides": " ".join(rest),
        "seeds": seed_spec(seeds),
        "seed_set": seed_set,
        "iterations": iterations,
        "untrained_pois_mean": c1["mean"],
        "untrained_pois_worst": c1["max"],
        "worst_seed": c1["worst_seed"],
        "criterion_1": c1["holds"],
        **{k: v for k, v in c2.items() if k != "holds"},
        "criterion_2": c2["holds"],
        "verdict": c1["holds"] and c2["holds"],
        "criteria": CRITERIA,
        "date": datetime.date.today().isoformat(),
    }
    write_row(table, row, replace)
    extra = {
        "finals": {m: dict(zip(seeds, map(float, f), strict=True)) for m, f in finals.items()},
        "per_seed": c1["per_seed"],
        "root": str(root),
        "table": str(table),
    }
    return row | extra


def main(argv: list[str] | None = None) -> int:
    """The command line (``--help``); prints the row as one JSON line. Bad input: one line
    naming the argument, exit 2."""
    radius = "experiment=uniform_tight 'env.layout.radius_range=[1.5,3.5]'"
    parser = OneLineParser(
        prog=PROG,
        description="judge a world candidate by both calibration criteria (train D++, D, G)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=f"examples:\n  {PROG} --seeds 1000-1009 --name current experiment=uniform_tight"
        f"\n  {PROG} --seeds 1000-1009 --name radius_1.5_3.5 {radius}"
        f"\n  {PROG} --reporting --seeds 0-9 --name radius_1.5_3.5 {radius}",
    )
    candidate_arguments(
        parser,
        root="runs' directory (multirun/calibration/<exp>/<name>)",
        table="the table (paper/results/calibration/<experiment>.csv)",
        iterations="training iterations (the experiment's)",
        overrides="experiment=<name> and the candidate's",
    )
    args = parser.parse_args(argv)
    return print_row(
        PROG, lambda: calibrate(args.overrides, args.name, **candidate_options(args, PROG))
    )


if __name__ == "__main__":
    raise SystemExit(main())
