"""``python -m paper.credit_search``: the search for a learned reward model that carries
D++'s credit, under a protocol written before any search run (2026-12-15;
paper/README.md, "Learned credit: the search protocol"), as the constants below:

* :data:`WORLD` (the search's name: its table and run directories) trained as
  :data:`EXPERIMENT`, the calibrated tight world when the protocol was written (round 3, POI
  radii U[1.5, 3.5]; round 4's U[1.25, 3.0] became ``experiment=uniform_tight`` after the
  search's rows, and its reporting runs are the paper profile's), :data:`TUNING_SEEDS` only
  (reporting seeds, below 1000, are refused), the world's iterations (300).
* :data:`CANDIDATES`, each trained with ``trainer.diagnostics=true`` through the seed axis (one
  in-process :func:`egr_gp.training.launch.run`, ``resume=auto``: a rerun reuses finished runs);
  D++ with the functional form (:data:`REFERENCE`) once on the same seeds, the ratio's reference.
* :func:`scores`: the final score per seed (:meth:`Run.final`, last 10 %) with its t interval
  and its ratio to D++'s (:func:`ratio_ci`, bootstrap); each diagnostic averaged per seed over
  ALL of training (:meth:`Run.overall`), then mean and t interval.
* :func:`judge`: the goal on the conservative end of each interval; :func:`select`: the rule.

Every candidate's row (failures included: ``status`` ``failed: ...``, blank scores) is appended
to ``paper/results/search/<world>.csv`` (:data:`COLUMNS`; a (candidate, seeds) row already
there only with ``--replace``) and printed as one JSON line; ``--select`` prints the table's
selection.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime
import json
import math
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from egr_gp.report.runs import Run, per_seed
from egr_gp.report.stats import mean_ci, ratio_ci
from egr_gp.training import metrics as M
from paper import configs
from paper.calibration import FIRST_TUNING_SEED, one_line, parse_seeds
from paper.candidates import OneLineParser, cell, seed_runs, seed_spec, to_json, write_table
from paper.claims import MIN_COSINE, MIN_SCORE_RATIO, MIN_SPEARMAN

PROG = "python -m paper.credit_search"
WORLD = "uniform_tight"
EXPERIMENT = "uniform_tight_r3"  # round 3's world: every row of the search ran on it
TUNING_SEEDS = range(FIRST_TUNING_SEED, FIRST_TUNING_SEED + 10)  # 1000-1009
REFERENCE = "dpp"  # D++ with the functional form: the score ratio's denominator
# name -> (family, overrides); model.priors: none (default), botorch, gamma (models/priors.py).
# The three rover-local prior and eq. 4 candidates were added on 2026-12-15 after the first rows
# (egr_paper, egr_local, egr_team) had been seen, when SparseGPConfig gained model.priors; the
# selection rule below did not change (paper/README.md, the search protocol).
_TEAM_BOTORCH = ("method=egr_team", "model.priors=botorch")  # the team selection's model
_RADII = ("reward.stones_near_pois=0",)  # the sensor rule off, for the radii rule
CANDIDATES: dict[str, tuple[str, tuple[str, ...]]] = {
    "egr_paper": ("reference", ("method=egr_sparse",)),  # EGR as the paper writes it
    "egr_local": ("rover_local", ("method=egr_local",)),  # poi_relative features
    "egr_sparse_cap3": ("rover_local", ("method=egr_sparse", "reward.features.count_cap=3")),
    "egr_local_gamma": ("rover_local", ("method=egr_local", "model.priors=gamma")),
    "egr_local_botorch": ("rover_local", ("method=egr_local", "model.priors=botorch")),
    "egr_local_eq4": ("rover_local", ("method=egr_local", "variant=eq4")),  # G_hat(z) for G(z)
    "egr_team": ("team", ("method=egr_team",)),  # anchored, no priors
    "egr_team_unanchored": ("team", ("method=egr_team", "reward.anchored=false")),
    "egr_team_botorch": ("team", ("method=egr_team", "model.priors=botorch")),
    "egr_team_gamma": ("team", ("method=egr_team", "model.priors=gamma")),
    "nn": ("baseline", ("method=nn",)),  # the NN baseline
    # The partner side of the credit (added 2026-12-20, before any run of them; the selection
    # rule did not change): the team GP's G_hat(z_-i) alone as D's counterfactual, no stones
    # ("team D"); optimism in units of the prior std (it follows the posterior as it contracts);
    # stepping stones within k radii of a POI (reward.stones_within_radii, a rule in each POI's
    # own radius, for the coupling sweep to share) for both families. The k the coupling sweep
    # takes is that of the radii candidate select()'s key ranks first in the team family (k = 1
    # on a tie); paper/README.md, "The partner side".
    "egr_team_botorch_d": ("team", (*_TEAM_BOTORCH, "reward.kind=d_team")),
    "egr_team_botorch_normalize": ("team", (*_TEAM_BOTORCH, "reward.std_transform=normalize")),
    "egr_team_botorch_radii1": ("team", (*_TEAM_BOTORCH, *_RADII, "reward.stones_within_radii=1")),
    "egr_team_botorch_radii2": ("team", (*_TEAM_BOTORCH, *_RADII, "reward.stones_within_radii=2")),
    # added 2026-12-20 with the features it needs, while the five above ran, before it ran: the
    # team GP over states that see whether the nearest POI's coupling is met (a step feature)
    "egr_team_botorch_occupancy": (
        "team",
        (*_TEAM_BOTORCH, "reward.features.kind=poi_occupancy"),
    ),
    "egr_local_eq4_radii1": (
        "rover_local",
        ("method=egr_local", "variant=eq4", *_RADII, "reward.stones_within_radii=1"),
    ),
}
FAMILIES = ("reference", "rover_local", "team", "baseline")
SELECTED = ("rover_local", "team")  # the families select() picks one model of
ALWAYS_REPORTED = ("egr_paper", "nn")  # reported whatever they score

# the goal, each judged on the conservative end of its 95 % interval
MAX_GMINUS_EXCESS = 0.0  # UPPER end of (RMSE of G_hat(z_-i)) - (trivial RMSE) must be < this
# MIN_SPEARMAN: LOWER end of the reward Spearman to D++ must be >= this; MIN_COSINE: LOWER end of
# the gradient cosine to D++; MIN_SCORE_RATIO: LOWER end of the final score / D++'s (bootstrap).
# One source with the report's credit claims (paper.claims; 0.6, 0.5, 0.7).
STRETCH_COSINE = 0.8  # the stretch: LOWER end of the cosine >= this
STRETCH_SCORE_RATIO = 0.9  # and LOWER end of the ratio >= this
GOAL = ("gminus_better", "spearman_ok", "cosine_ok", "score_ok")
CRITERIA = (
    f"goal: upper end of the 95 % t interval of RMSE(G_hat(z_-i)) - RMSE(trivial) < "
    f"{MAX_GMINUS_EXCESS:g}; lower end of the reward Spearman's >= {MIN_SPEARMAN:g}; lower end "
    f"of the gradient cosine's >= {MIN_COSINE:g}; lower end of the bootstrap interval of final / "
    f"D++ final >= {MIN_SCORE_RATIO:g}; stretch: cosine lower end >= {STRETCH_COSINE:g} and "
    f"ratio lower end >= {STRETCH_SCORE_RATIO:g}"
)

# every training run: bookkeeping only (none changes a seed's results)
TRAIN_SETTINGS = ("trainer.threads=2", "trainer.progress=false", "trainer.posterior_maps=[]")
TRAIN_SETTINGS += ("resume=auto",)
# keys the protocol sets itself, refused among the extra overrides (with reward.*, model.*)
MANAGED = ("experiment", "method", "trainer.seed", "trainer.seed_batch", "trainer.iterations")
MANAGED += ("trainer.diagnostics", *(s.split("=")[0] for s in TRAIN_SETTINGS))
PROTOCOL_NEUTRAL = ("trainer.device",)  # extra overrides a protocol row may carry
SCORE_KEYS = tuple(
    "final final_lo final_hi dpp_final ratio ratio_lo ratio_hi gminus_rmse gminus_rmse_trivial "
    "gminus_excess gminus_excess_lo gminus_excess_hi spearman spearman_lo spearman_hi cosine "
    "cosine_lo cosine_hi".split()
)
VERDICT_KEYS = (*GOAL, "met", "goal", "stretch")
COLUMNS = (
    *"world candidate family overrides extra seeds iterations protocol status".split(),
    *SCORE_KEYS,
    *VERDICT_KEYS,
    "criteria",
    "date",
)


class SearchError(ValueError):
    """A search that must not run (bad input) or whose reference cannot be read."""


def check_seeds(seeds: range) -> None:
    """A SearchError unless ``seeds`` are at least 2 tuning seeds (all >= 1000)."""
    spec = seed_spec(seeds)
    if len(seeds) < 2:
        raise SearchError(f"--seeds must name at least 2 seeds (an interval), got {spec}")
    if seeds[0] < FIRST_TUNING_SEED:
        raise SearchError(
            f"--seeds {spec} include reporting seeds (< {FIRST_TUNING_SEED}): the search tunes "
            f"on seeds >= {FIRST_TUNING_SEED} only (the protocol's {seed_spec(TUNING_SEEDS)})"
        )


def check_only(spec: str | None) -> list[str]:
    """The candidates ``--only a,b`` names, in :data:`CANDIDATES`' order (all of them for
    None); a SearchError naming an unknown one and the choices."""
    if spec is None:
        return list(CANDIDATES)
    names = [n.strip() for n in spec.split(",")]
    for n in names:
        if n not in CANDIDATES:
            raise SearchError(f"--only: no candidate {n!r} (choose from {', '.join(CANDIDATES)})")
    return [n for n in CANDIDATES if n in names]


def check_extra(overrides: Iterable[str]) -> list[str]:
    """The extra overrides (added to every run: a smaller world for a test, trainer.device), or
    a SearchError for one that sets what the protocol sets (:data:`MANAGED`, reward.*,
    model.*, variant, hydra.*)."""
    out = list(overrides)
    for o in out:
        key = o.split("=", 1)[0].lstrip("+~")
        if key in MANAGED or key.split(".")[0] in ("reward", "model", "variant", "hydra"):
            hint = " (use --iterations)" if key == "trainer.iterations" else ""
            raise SearchError(f"override {o!r}: {key} is set by the search protocol itself{hint}")
    return out


def _nan(v) -> float:
    """A cell as a float (nan for a blank, None or text)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _flag(v) -> bool:
    return v is True or v == "pass"  # a bool or its table cell


def _rank(v) -> float:
    """A cell as a number to rank by (nan lowest)."""
    return -math.inf if math.isnan(_nan(v)) else _nan(v)


def scores(runs: list[Run], dpp_finals: np.ndarray) -> dict[str, float]:
    """:data:`SCORE_KEYS` of a candidate from its runs (one per seed) and D++'s final scores
    ``[S]`` on the same seeds (see the module docstring); nan where a run lacks a column."""
    finals = per_seed(runs)
    out: dict[str, float] = {}
    out["final"], out["final_lo"], out["final_hi"] = mean_ci(finals)
    out["dpp_final"] = float(np.mean(dpp_finals))
    out["ratio"], out["ratio_lo"], out["ratio_hi"] = ratio_ci(finals, dpp_finals)
    rmse = per_seed(runs, M.DIAG_GMINUS_RMSE, overall=True)
    trivial = per_seed(runs, M.DIAG_GMINUS_RMSE_TRIVIAL, overall=True)
    out["gminus_rmse"], out["gminus_rmse_trivial"] = float(rmse.mean()), float(trivial.mean())
    for key, values in (
        ("gminus_excess", rmse - trivial),
        ("spearman", per_seed(runs, M.DIAG_REWARD_SPEARMAN, overall=True)),
        ("cosine", per_seed(runs, M.DIAG_GRAD_COSINE, overall=True)),
    ):
        out[key], out[f"{key}_lo"], out[f"{key}_hi"] = mean_ci(values)
    return out


def judge(row: Mapping) -> dict:
    """:data:`VERDICT_KEYS` from a row's interval ends (numbers or table cells; nan fails):
    each goal criterion, ``met`` (how many of the four hold), ``goal`` (all four) and
    ``stretch`` (the goal, the cosine's lower end >= 0.8 and the ratio's >= 0.9)."""
    cos_lo, ratio_lo = _nan(row["cosine_lo"]), _nan(row["ratio_lo"])
    out = {
        "gminus_better": _nan(row["gminus_excess_hi"]) < MAX_GMINUS_EXCESS,
        "spearman_ok": _nan(row["spearman_lo"]) >= MIN_SPEARMAN,
        "cosine_ok": cos_lo >= MIN_COSINE,
        "score_ok": ratio_lo >= MIN_SCORE_RATIO,
    }
    met = sum(out.values())
    stretch = met == len(GOAL) and cos_lo >= STRETCH_COSINE and ratio_lo >= STRETCH_SCORE_RATIO
    return out | {"met": met, "goal": met == len(GOAL), "stretch": stretch}


def select(rows: Iterable[Mapping]) -> dict[str, str | None]:
    """The selection rule, fixed before any reporting run: ``{family: candidate}`` for each of
    :data:`SELECTED` (None where no row qualifies). Only rows of the protocol (``protocol``
    pass: world, tuning seeds 1000-1009, the world's iterations) that trained (``status`` ok)
    compete; within a family the winner meets the most goal criteria (:func:`judge`, recomputed
    from the interval ends), ties broken by the higher lower end of the gradient cosine's
    interval, then the higher lower end of the score ratio's, then the earlier candidate in
    :data:`CANDIDATES`. :data:`ALWAYS_REPORTED` are reported beside them whatever they score."""
    order = list(CANDIDATES)
    best: dict[str, tuple] = {}
    for row in rows:
        family, name = row.get("family"), row.get("candidate")
        if family not in SELECTED or not _flag(row.get("protocol")) or row.get("status") != "ok":
            continue
        place = order.index(name) if name in order else len(order)
        key = (judge(row)["met"], _rank(row["cosine_lo"]), _rank(row["ratio_lo"]), -place)
        if family not in best or key > best[family][0]:
            best[family] = (key, name)
    return {f: best[f][1] if f in best else None for f in SELECTED}


def read_table(path: Path) -> list[dict]:
    """The table's rows (none without a file); a SearchError for a header not :data:`COLUMNS`."""
    if not path.exists():
        return []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise SearchError(f"--table {path} has other columns than a search table's")
    return rows


def _key(row: Mapping) -> tuple:
    return (row["world"], row["candidate"], row["seeds"])


def check_new(path: Path, key: tuple, replace: bool) -> None:
    """A SearchError when ``path`` holds the row ``key`` (world, candidate, seeds), unless
    ``replace``."""
    if not replace and any(_key(r) == key for r in read_table(path)):
        raise SearchError(
            f"--table {path} already holds candidate {key[1]!r} on seeds {key[2]}: --replace to "
            "replace its row"
        )


def write_row(path: Path, row: Mapping, replace: bool) -> None:
    """Append ``row`` to the table at ``path`` (made with its header if new); with ``replace``,
    the row of the same world, candidate and seeds is replaced where it stands."""
    check_new(path, _key(row), replace)
    cells = {k: cell(row[k]) for k in COLUMNS}
    rows = read_table(path)
    if any(_key(r) == _key(row) for r in rows):
        rows = [cells if _key(r) == _key(row) else r for r in rows]
    else:
        rows.append(cells)
    write_table(path, COLUMNS, rows)


def train_overrides(own, extra, seeds, iterations, diagnostics: bool) -> list[str]:
    return [
        f"experiment={EXPERIMENT}",
        *extra,
        *own,
        f"trainer.iterations={iterations}",
        f"trainer.seed={seeds[0]}",
        f"trainer.seed_batch={len(seeds)}",
        f"trainer.diagnostics={str(diagnostics).lower()}",
        *TRAIN_SETTINGS,
    ]


def _runs(out_dir: Path, seeds: range) -> list[Run]:
    """The finished runs of ``seeds`` under ``out_dir`` (``seed<k>``), or a SearchError."""
    return seed_runs(out_dir, seeds, SearchError)


def _train(cfg, out_dir: Path, overrides: list[str], seeds: range) -> list[Run]:
    """Train (or reuse) the seeds of one job and read its runs."""
    from egr_gp.training.launch import run

    run(cfg, out_dir, overrides)
    return _runs(out_dir, seeds)


def search(
    seeds: range = TUNING_SEEDS,
    only: list[str] | None = None,
    extra: Iterable[str] = (),
    *,
    root: str | Path | None = None,
    table: str | Path | None = None,
    iterations: int | None = None,
    replace: bool = False,
    say=None,
    emit=None,
) -> list[dict]:
    """Train D++ and the candidates ``only`` (all by default) on ``seeds``, score and judge
    each, append each row to ``table`` (as it finishes) and hand it to ``emit``; returns the
    rows (:data:`COLUMNS` plus ``finals``: ``{seed: final score}``, blank for a failure, and
    ``root``). Every check (seeds, names, overrides, configs, the table, the run directories'
    plans) comes before any rollout. ``say``: called with a line of progress."""
    from egr_gp.training.launch import plan

    say, emit = say or (lambda line: None), emit or (lambda row: None)
    check_seeds(seeds)
    names = check_only(None if only is None else ",".join(only))
    extra = check_extra(extra)
    if iterations is not None and (isinstance(iterations, bool) or iterations < 1):
        raise SearchError(f"--iterations must be an integer >= 1, got {iterations!r}")
    default = configs.compose([f"experiment={EXPERIMENT}", *extra])[1].trainer.iterations
    iterations = iterations or default
    root = Path(root or Path("multirun", "search", WORLD))
    table = Path(table or Path("paper", "results", "search", f"{WORLD}.csv"))
    for name in names:
        check_new(table, (WORLD, name, seed_spec(seeds)), replace)
    protocol = (
        seeds == TUNING_SEEDS
        and iterations == default
        and all(o.split("=", 1)[0].lstrip("+~") in PROTOCOL_NEUTRAL for o in extra)
    )
    jobs = {}
    for name in [REFERENCE, *names]:
        own = ("method=dpp",) if name == REFERENCE else CANDIDATES[name][1]
        train = train_overrides(own, extra, seeds, iterations, name != REFERENCE)
        cfg, config = configs.compose(train)
        for k in seeds:  # what launch.run will do for each seed; refused runs stop us here
            one = dataclasses.replace(config.trainer, seed=k, seed_batch=1)
            plan(dataclasses.replace(config, trainer=one), root / name / f"seed{k}", "auto")
        jobs[name] = (cfg, train)
    say(f"D++ (the reference): seeds {seed_spec(seeds)}, {iterations} iterations, in {root}")
    cfg, train = jobs[REFERENCE]
    try:
        dpp = per_seed(_train(cfg, root / REFERENCE, train, seeds))
    except Exception as e:  # noqa: BLE001 - no reference, no ratio: nothing to judge
        raise SearchError(f"the D++ reference did not train: {one_line(e)}") from e
    rows = []
    for name in names:
        family, own = CANDIDATES[name]
        cfg, train = jobs[name]
        say(f"{name} ({family}): {' '.join(own)}")
        status, score, finals = "ok", dict.fromkeys(SCORE_KEYS, math.nan), {}
        try:
            runs = _train(cfg, root / name, train, seeds)
            score = scores(runs, dpp)
            finals = {r.seed: r.final() for r in runs}
        except Exception as e:  # noqa: BLE001 - a failed candidate is a row of the table
            status = f"failed: {type(e).__name__}: {one_line(e)}"
            say(f"{name} {status}")
        score["dpp_final"] = float(np.mean(dpp))
        row = {
            "world": WORLD,
            "candidate": name,
            "family": family,
            "overrides": " ".join(own),
            "extra": " ".join(extra),
            "seeds": seed_spec(seeds),
            "iterations": iterations,
            "protocol": protocol,
            "status": status,
            **score,
            **judge(score),
            "criteria": CRITERIA,
            "date": datetime.date.today().isoformat(),
        }
        write_row(table, row, replace)
        rows.append(row | {"finals": finals, "root": str(root / name)})
        emit(rows[-1])
    return rows


def main(argv: list[str] | None = None) -> int:
    """The command line (``--help``); prints one JSON line per candidate (``--select``: one
    line, the selection from the table). Bad input: one line naming the argument, exit 2."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from egr_gp.training.checkpoint import CheckpointError

    listing = "\n".join(f"  {n:<20} {f:<12} {' '.join(o)}" for n, (f, o) in CANDIDATES.items())
    parser = OneLineParser(
        prog=PROG,
        description=f"the learned-credit search on {WORLD} (protocol written 2026-12-15)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=f"candidates (name, family, overrides; each with trainer.diagnostics=true):\n"
        f"{listing}\n\n{CRITERIA}\n\nexamples:\n  {PROG}\n  {PROG} --only egr_team,egr_local"
        f"\n  {PROG} --select",
    )
    parser.add_argument("--seeds", default=seed_spec(TUNING_SEEDS), help="first-last, >= 1000")
    parser.add_argument("--only", help="comma-separated candidates (default: all)")
    parser.add_argument("--iterations", type=int, help="training iterations (the world's)")
    parser.add_argument("--root", help=f"runs go to <root>/<name> (multirun/search/{WORLD})")
    parser.add_argument("--table", help=f"the table (paper/results/search/{WORLD}.csv)")
    parser.add_argument("--replace", action="store_true", help="replace a candidate's row")
    parser.add_argument("--select", action="store_true", help="print the selection and exit")
    parser.add_argument("overrides", nargs="*", help="added to every run (e.g. trainer.device)")
    args = parser.parse_args(argv)
    say = lambda line: print(f"{PROG}: {line}", file=sys.stderr, flush=True)  # noqa: E731
    emit = lambda row: print(json.dumps(to_json(row)), flush=True)  # noqa: E731
    try:
        if args.select:
            table = Path(args.table or Path("paper", "results", "search", f"{WORLD}.csv"))
            if not table.is_file():
                raise SearchError(f"--table {table}: no such table (nothing to select from)")
            rows = read_table(table)
            if not rows:
                raise SearchError(f"--table {table} holds no candidate's row")
            print(json.dumps({"selected": select(rows), "always_reported": ALWAYS_REPORTED}))
            return 0
        search(
            parse_seeds(args.seeds),
            check_only(args.only),
            args.overrides,
            root=args.root,
            table=args.table,
            iterations=args.iterations,
            replace=args.replace,
            say=say,
            emit=emit,
        )
    except (ValueError, HydraException, OmegaConfBaseException, CheckpointError, OSError) as e:
        print(f"{PROG}: error: {one_line(e)}", file=sys.stderr)
        raise SystemExit(2) from None
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
