"""``python -m paper.calibrate_coupling``: judge one coupling's world of the coupling
sweep and add its row to ``paper/results/calibration/coupling_sweep.csv``.

The world is ``experiment=coupling_sweep env.layout.coupling=<c>`` (its per-coupling table of
episode length, iterations, POIs and rovers) plus the candidate's overrides. D++ with the
functional form and, from coupling :data:`MARGIN_FROM_COUPLING`, D are trained on the seeds
through the seed axis (one in-process :func:`egr_gp.training.launch.run` each, ``resume=auto``).
The criteria, written before any run they judge (:mod:`paper.calibration`):

* ``pois``: the lower end of the 95 % t interval over seeds of D++'s POIs observed per episode
  (each seed's mean over the last 10 % of iterations) is >= :data:`MIN_FINAL_POIS`;
* ``margin`` (coupling >= :data:`MARGIN_FROM_COUPLING`): the lower end of the bootstrap 95 %
  interval of D++ / D (final scores) is >= :data:`MIN_RATIO_LOWER_END`, as in
  :mod:`paper.calibrate`, with one difference (:func:`margin_interval`): a resample in
  which D's mean is 0 and D++'s is not is an infinite ratio, kept in the percentiles, not dropped
  (at high coupling D often scores exactly 0, and D++ > 0 then clears it by any margin; this
  rule was written after the first screening row, coupling 6, showed D = 0 on every seed; that
  row fails on its POIs either way).

The verdict passes iff both hold. Tuning seeds (>= 1000) unless ``--reporting``.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import math
from pathlib import Path

from egr_gp.report.runs import per_seed
from egr_gp.report.stats import BOOTSTRAP, mean_ci, ratio_ci
from egr_gp.training import metrics as M
from paper import configs
from paper.calibrate import CalibrationError, check_seeds
from paper.calibration import (
    MARGIN_FROM_COUPLING,
    MIN_FINAL_POIS,
    MIN_RATIO_LOWER_END,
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

PROG = "python -m paper.calibrate_coupling"
EXPERIMENT = "coupling_sweep"
COUPLINGS = range(2, 10)
TRAIN_SETTINGS = (
    "trainer.threads=2",
    "trainer.progress=false",
    "trainer.posterior_maps=[]",
    "trainer.diagnostics=false",
    "resume=auto",
)
MANAGED = ("experiment", "env.layout.coupling", "method", "reward", "trainer.seed")
MANAGED += ("trainer.seed_batch", "trainer.iterations", *(s.split("=")[0] for s in TRAIN_SETTINGS))
CRITERIA = (
    f"pois: lower end of the 95 % t interval of D++'s POIs observed per episode (last 10 %) >= "
    f"{MIN_FINAL_POIS:g}; margin (coupling >= {MARGIN_FROM_COUPLING}): lower end of the "
    f"bootstrap 95 % interval ({BOOTSTRAP} resamples, unpaired) of D++/D >= "
    f"{MIN_RATIO_LOWER_END:g}"
)
COLUMNS = tuple(
    "coupling candidate overrides seeds seed_set iterations episode_length n_pois n_rovers "
    "dpp_pois dpp_pois_lo dpp_pois_hi pois_ok dpp_final d_final dpp_over_d dpp_over_d_lo "
    "dpp_over_d_hi margin_ok verdict criteria date".split()
)


def check_coupling(coupling: int) -> int:
    if isinstance(coupling, bool) or not isinstance(coupling, int) or coupling not in COUPLINGS:
        raise CalibrationError(
            f"--coupling must be an integer in [{COUPLINGS[0]}, {COUPLINGS[-1]}], got {coupling!r}"
        )
    return coupling


def check_overrides(overrides: list[str]) -> list[str]:
    for o in overrides:
        key = o.split("=", 1)[0].lstrip("+~")
        if key in MANAGED or key.startswith("hydra"):
            hint = (
                " (use --coupling / --iterations)" if key.startswith(("env.l", "trainer.i")) else ""
            )
            raise CalibrationError(f"override {o!r}: {key} is set by the calibration itself{hint}")
    return list(overrides)


def judge(pois, dpp, d, coupling: int) -> dict:
    """The criteria from per-seed arrays: D++'s final POIs per episode ``pois``, final scores
    ``dpp`` and ``d`` (None below :data:`MARGIN_FROM_COUPLING`)."""
    m, lo, hi = mean_ci(pois)
    out = {"dpp_pois": m, "dpp_pois_lo": lo, "dpp_pois_hi": hi}
    out["pois_ok"] = not math.isnan(lo) and lo >= MIN_FINAL_POIS
    out["dpp_final"] = float(sum(dpp) / len(dpp))
    if d is None:
        out |= dict.fromkeys(("d_final", "dpp_over_d", "dpp_over_d_lo", "dpp_over_d_hi"), math.nan)
        out["margin_ok"] = ""  # not asked at this coupling
    else:
        r, r_lo, r_hi = margin_interval(dpp, d)
        out |= {"d_final": float(sum(d) / len(d)), "dpp_over_d": r}
        out |= {"dpp_over_d_lo": r_lo, "dpp_over_d_hi": r_hi}
        out["margin_ok"] = not math.isnan(r_lo) and r_lo >= MIN_RATIO_LOWER_END
    out["verdict"] = out["pois_ok"] and out["margin_ok"] in ("", True)
    return out


def margin_interval(a, b) -> tuple[float, float, float]:
    """D++ / D with its interval: the report's :func:`~egr_gp.report.stats.ratio_ci` (same
    resamples) with ``keep_infinite`` (a resample where D's mean is 0 and D++'s is not is an
    infinite ratio, kept)."""
    return ratio_ci(a, b, keep_infinite=True)


def _key(row: dict) -> tuple[str, str, str]:
    return (str(row["coupling"]), str(row["candidate"]), str(row["seeds"]))


def calibrate_coupling(
    coupling: int,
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
    """Judge the candidate ``name`` (``overrides`` on the coupling's world) on ``seeds``; write
    its row to ``table`` and return it (:data:`COLUMNS`, ``finals`` and ``root``). Every check
    comes before any rollout."""
    from egr_gp.training.launch import plan, run

    say = say or (lambda line: None)
    if not isinstance(name, str) or not PLAIN_NAME.fullmatch(name):
        raise CalibrationError(
            f"--name must be plain (letters, digits, '_', '.', '-'; at most 64), got {name!r}"
        )
    coupling = check_coupling(coupling)
    seed_set = check_seeds(seeds, reporting)
    rest = check_overrides(overrides)
    if iterations is not None and (isinstance(iterations, bool) or iterations < 1):
        raise CalibrationError(f"--iterations must be an integer >= 1, got {iterations!r}")
    world = [f"experiment={EXPERIMENT}", f"env.layout.coupling={coupling}", *rest]
    _, base = configs.compose(world)
    iterations = iterations or base.trainer.iterations
    root = Path(root or Path("multirun", "calibration", EXPERIMENT, f"c{coupling}", name))
    table = Path(table or Path("paper", "results", "calibration", f"{EXPERIMENT}.csv"))
    key = (str(coupling), name, seed_spec(seeds))
    rows = read_rows(table, COLUMNS, CalibrationError)
    if not replace and any(_key(r) == key for r in rows):
        raise CalibrationError(
            f"--table {table} already holds candidate {name!r} at coupling {coupling} on seeds "
            f"{key[2]}: give another --name, or --replace to replace its row"
        )
    methods = ("dpp", "d") if coupling >= MARGIN_FROM_COUPLING else ("dpp",)
    jobs = []
    for method in methods:
        train = [*world, f"method={method}", f"trainer.iterations={iterations}"]
        train += [f"trainer.seed={seeds[0]}", f"trainer.seed_batch={len(seeds)}", *TRAIN_SETTINGS]
        cfg, config = configs.compose(train)
        for k in seeds:  # what launch.run will do for each seed; refused runs stop us here
            one = dataclasses.replace(config.trainer, seed=k, seed_batch=1)
            plan(dataclasses.replace(config, trainer=one), root / method / f"seed{k}", "auto")
        jobs.append((method, cfg, train))
    runs = {}
    for method, cfg, train in jobs:
        say(f"coupling {coupling}: {method}, seeds {seed_spec(seeds)}, {iterations} iterations")
        run(cfg, root / method, train)
        runs[method] = seed_runs(root / method, seeds, CalibrationError)
    pois = per_seed(runs["dpp"], M.POIS_OBSERVED)
    finals = {m: per_seed(r) for m, r in runs.items()}
    verdict = judge(pois, finals["dpp"], finals.get("d"), coupling)
    row = {
        "coupling": coupling,
        "candidate": name,
        "overrides": " ".join(rest),
        "seeds": seed_spec(seeds),
        "seed_set": seed_set,
        "iterations": iterations,
        "episode_length": base.env.episode_length,
        "n_pois": base.env.layout.n_pois,
        "n_rovers": base.env.n_rovers,
        **verdict,
        "criteria": CRITERIA,
        "date": datetime.date.today().isoformat(),
    }
    cells = {k: cell(row[k]) for k in COLUMNS}
    rows = [r for r in rows if _key(r) != key] if replace else rows
    write_table(table, COLUMNS, [*rows, cells])
    out = {"pois": dict(zip(seeds, map(float, pois), strict=True))}
    out |= {m: dict(zip(seeds, map(float, f), strict=True)) for m, f in finals.items()}
    return row | {"finals": out, "root": str(root), "table": str(table)}


def main(argv: list[str] | None = None) -> int:
    """The command line (``--help``); prints the row as one JSON line. Bad input: one line
    naming the argument, exit 2."""
    parser = OneLineParser(
        prog=PROG,
        description="judge one coupling's world of the coupling sweep (train D++, and D from "
        f"coupling {MARGIN_FROM_COUPLING})",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=f"{CRITERIA}\n\nexamples:\n  {PROG} --coupling 6 --name table"
        f"\n  {PROG} --coupling 6 --name t45 env.episode_length=45"
        f"\n  {PROG} --reporting --seeds 0-9 --coupling 6 --name table",
    )
    parser.add_argument("--coupling", type=int, required=True, help="2 .. 9")
    candidate_arguments(
        parser,
        root="runs (multirun/calibration/coupling_sweep/c<c>/<name>)",
        table="the table (paper/results/calibration/coupling_sweep.csv)",
        iterations="training iterations (the table's)",
        overrides="the candidate's overrides of the world",
    )
    args = parser.parse_args(argv)
    return print_row(
        PROG,
        lambda: calibrate_coupling(
            args.coupling, args.overrides, args.name, **candidate_options(args, PROG)
        ),
    )


if __name__ == "__main__":
    raise SystemExit(main())
