"""``egr-report``: the tables and figures of any sweep of runs.

Learning curves, final-score tables, trajectories and posterior-std maps from sweep directories.

Reads every run directory (one with ``metrics.csv``) under the given roots, groups them
(:mod:`egr_gp.report.runs`), and writes per sweep ``<out>/<sweep>/``: ``final_scores.csv``,
``curves*.png``, ``trajectories*.png``, ``posterior_std*.png``, with ``trainer.diagnostics``
``diagnostics.csv`` and ``diagnostics*.png`` (counterfactual fidelity per method) and, for a
coupling sweep, ``final_vs_coupling.png`` and ``final_pois.csv`` (POIs observed per episode at
the end, per coupling and method, with its 95 % interval); and at the top ``summary.md`` (all
tables). A caller with claims to judge (:class:`Claims`; the paper's reproduction has one) adds
``claims.csv`` / ``claims.md``: each claim with its statistic, our number, its criterion and the
verdict.

Statistics are per seed (:mod:`egr_gp.report.stats`): the final score is the mean
training-batch objective over the last 10 % of iterations; 95 % Student t intervals; Welch's t
and Mann-Whitney U tests against the reference group (EGR with the exact GP, else the sparse GP;
in an ablation, the sweep's default setting); bootstrap intervals for ratios.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

from egr_gp.report import figures, tables
from egr_gp.report.runs import (
    Run,
    check_one_run_per_seed,
    facet_label,
    group_runs,
    label,
    scan_roots,
    sweep_defaults,
)
from egr_gp.training import metrics as M

EXAMPLES = """examples:
  egr-report multirun/2026-12-14/10-00-00 --out results/mine  # any egr-train -m sweep
  egr-report multirun/a multirun/b --out results/both         # several roots, one report
  egr-report multirun/mine --allow-partial                    # include unfinished runs too
  egr-report multirun/mine --out results/mine --update        # rerun sweeps only; the other
                                       # sweeps' tables in results/mine stay
  egr-report multirun/mine --out results/mine --update --drop old  # ... except sweep old's

Bad or unfinished runs are named on stderr and in summary.md and left out of the statistics
(exit 2, nothing written, when no usable run is left).
"""


class Claims(Protocol):
    """What a report judges beyond its tables (a paper's claims; :mod:`paper.report` has one):
    rows of :attr:`fields` per sweep, in the order :meth:`order` gives, and the text of
    ``claims.md`` around the table of verdicts."""

    fields: Sequence[str]

    def judge(self, by_sweep: dict[str, Any]) -> list[dict[str, str]]:
        """The claims' rows for the grouped runs of each sweep (``{sweep: group_runs(...)}``)."""
        ...

    def order(self, rows: list[dict[str, str]]) -> list[dict[str, str]]:
        """``rows`` (judged now and kept from an earlier report) in the claims' own order."""
        ...

    def document(self, table: list[str]) -> str:
        """``claims.md``: the criteria and ``table`` (Markdown lines; empty: no claim judged)."""
        ...


def report(
    roots: list[str | Path],
    out: str | Path,
    allow_partial: bool = False,
    update: bool = False,
    claims: Claims | None = None,
    drop: Sequence[str] = (),
) -> dict[str, Any]:
    """Write everything for the runs under ``roots`` into ``out``; returns what was written.

    Bad and unfinished runs (:func:`~egr_gp.report.runs.scan_runs`) are named on stderr and in
    ``summary.md`` and left out of the statistics (unfinished ones are kept with
    ``allow_partial``); with no usable run, or ``out`` an existing file, nothing is written (a
    ValueError).

    With ``update``, the sweeps found replace their own outputs in ``out`` and every other sweep
    of the report already there keeps its claims rows, its ``summary.md`` section and its folder
    (for rerunning some sweeps of a profile whose other run directories are gone). ``drop``
    (with ``update`` only) names sweeps of that report that are not kept: a sweep a profile no
    longer has loses its claims rows, its section and its folder's report files.

    With ``claims`` (:class:`Claims`), ``claims.csv`` and ``claims.md`` hold its verdicts and
    ``summary.md`` a section of them; under ``update``, claims.csv is then the one a report of all
    the runs would write (rows in the claims' order, grouped by sweep), with the kept sweeps'
    rows as judged when they were reported (a claim written since has no row for them).
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is an existing file; it must name a directory")
    drop = list(drop)
    if drop and not update:
        raise ValueError("--drop needs --update (it names sweeps of the report already in --out)")
    runs, skipped = scan_roots(roots, allow_partial)
    for s in skipped:
        print(f"egr-report: skipped {s.path}: {s.reason}", file=sys.stderr)
    if not runs:
        raise ValueError(
            f"no usable runs (directories with a complete metrics.csv) under "
            f"{[str(r) for r in roots]}" + (f"; {len(skipped)} skipped" if skipped else "")
        )
    sweeps: dict[str, list[Run]] = defaultdict(list)
    for r in runs:
        sweeps[r.sweep].append(r)
    by_sweep = {sweep: group_runs(sruns) for sweep, sruns in sorted(sweeps.items())}
    for sweep, grouped in by_sweep.items():  # before anything is written
        check_one_run_per_seed(grouped, sweep)
    if drop:
        _check_drop(out, drop, set(sweeps))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"--out {out}: cannot create the directory ({e.strerror})") from None
    summaries, written = [], []
    for sweep, sruns in sorted(sweeps.items()):
        grouped = by_sweep[sweep]
        rows = tables.final_table(sweep, grouped, sweep_defaults(sruns))
        diagnostics = tables.diagnostic_table(sweep, grouped)
        summaries.append((sweep, rows, diagnostics))
        written += _sweep_outputs(out / sweep, sweep, grouped, rows, diagnostics)
    claim_rows: list[dict[str, str]] = []
    kept_claims, kept_sections = _kept(out, set(sweeps) | set(drop)) if update else ([], {})
    for sweep in drop:  # _check_drop: a name of the report's, no link
        if (out / sweep).is_dir():
            _remove_stale(out / sweep, set())
            if not any((out / sweep).iterdir()):
                (out / sweep).rmdir()
    if claims is not None:
        claim_rows = claims.order(claims.judge(by_sweep) + kept_claims)
        tables.write_csv(out / "claims.csv", claim_rows, claims.fields)
    claim_table = ["| claim | statistic | ours | verdict |", "|---|---|---|---|"] + [
        f"| {c['claim']} | {c['statistic']} | {c['value']} | {c['verdict']} |" for c in claim_rows
    ]
    lines = [
        "# egr-report summary",
        "",
        f"Runs: {len(runs)} in {len(sweeps)} sweeps. Final score = mean training-batch "
        "objective over the last 10 % of iterations, one number per seed; 95 % Student t "
        "CI; tests against the reference row (Welch t, Mann-Whitney U).",
        "",
    ]
    if kept_sections:
        lines += [
            f"Kept from the report already in this directory (egr-report --update): the "
            f"sections and claims of {', '.join(sorted(kept_sections))}; their runs are not "
            "counted above, and their claims rows are as judged then (a claim written since "
            "has no row for them until they are reported again).",
            "",
        ]
    if skipped:
        lines += [
            "## Skipped runs",
            "",
            "Left out of every statistic below:",
            "",
            "| run | why |",
            "|---|---|",
            *[f"| {s.path} | {s.reason} |" for s in skipped],
            "",
        ]
    if claim_rows:
        lines += ["## Claims", "", *claim_table, ""]
    sections = dict(kept_sections)
    for sweep, rows, diagnostics in summaries:
        sections[sweep] = [f"## {sweep}", "", tables.markdown_table(rows), ""]
        if diagnostics:
            sections[sweep] += [
                f"Counterfactual fidelity against the functional form ({sweep}; mean over "
                "training per seed, mean [95 % CI] over seeds):",
                "",
                tables.diagnostic_markdown(diagnostics),
                "",
            ]
    for sweep in sorted(sections):
        lines += sections[sweep]
    (out / "summary.md").write_text("\n".join(lines))
    if claims is not None:
        (out / "claims.md").write_text(claims.document(claim_table if claim_rows else []))
    return {
        "runs": len(runs),
        "skipped": [str(s.path) for s in skipped],
        "sweeps": sorted(sweeps),
        "figures": [str(p) for p in written],
    }


NOT_SWEEPS = ("Claims", "Skipped runs")  # summary.md's own sections


def _check_drop(out: Path, drop: list[str], reported: set[str]) -> None:
    """Each sweep of ``drop`` is one of the report in ``out`` (a claims row or a summary section
    of it, not just a folder), not one reported now, and its folder, if any, a real one (not a
    link out of ``out``)."""
    kept_claims, kept_sections = _kept(out, reported)
    known = {r.get("sweep") for r in kept_claims} | set(kept_sections)
    for sweep in drop:
        if not sweep or Path(sweep).name != sweep or sweep in (".", ".."):
            raise ValueError(f"--drop {sweep!r}: must be a sweep's name, not a path")
        if sweep in reported:
            raise ValueError(
                f"--drop {sweep}: that sweep is among the runs reported now (report it or drop "
                "it, not both)"
            )
        if sweep not in known:
            raise ValueError(
                f"--drop {sweep}: no such sweep in the report in {out} "
                f"(kept sweeps: {', '.join(sorted(known - {None})) or 'none'})"
            )
        if (out / sweep).is_symlink():
            raise ValueError(f"--drop {sweep}: {out / sweep} is a link; remove it by hand")


def _kept(out: Path, reported: set[str]) -> tuple[list[dict[str, str]], dict[str, list[str]]]:
    """The claims rows (claims.csv) and summary.md sections of the sweeps of the report in
    ``out`` that are not ``reported`` now (none where there is no report yet)."""
    claims, sections = [], {}
    if (out / "claims.csv").is_file():
        with open(out / "claims.csv", newline="") as f:
            claims = [r for r in csv.DictReader(f) if r.get("sweep") not in reported]
    if (out / "summary.md").is_file():
        name = None
        for line in (out / "summary.md").read_text().split("\n"):  # "\n".join's inverse
            if line.startswith("## "):
                name = line[3:].strip()
                name = None if name in NOT_SWEEPS or name in reported else name
                if name is not None:
                    sections[name] = []
            if name is not None:
                sections[name].append(line)
    return claims, sections


# the names of what _sweep_outputs writes into a sweep's folder (and only these are removed)
REPORT_FILES = (
    "final_scores.csv",
    "diagnostics.csv",
    "final_pois.csv",
    "curves*.png",
    "final_vs_coupling.png",
    "trajectories*.png",
    "diagnostics*.png",
    "posterior_std_*.png",
)


def _sweep_outputs(d: Path, sweep: str, grouped, rows, diagnostics) -> list[Path]:
    """One sweep's tables and figures (returns the figures); then :func:`_remove_stale`."""
    tables.write_csv(d / "final_scores.csv", rows, tables.TABLE_FIELDS + tables.share_columns(rows))
    csvs = [d / "final_scores.csv"]
    if diagnostics:
        tables.write_csv(d / "diagnostics.csv", diagnostics, tables.DIAGNOSTIC_FIELDS)
        csvs.append(d / "diagnostics.csv")
    written = [figures.plot_curves(d / "curves.png", grouped, sweep)]
    first = next(iter(next(iter(grouped.values())).values()))[0]
    for col, value in M.value_columns(first.metrics).items():
        written.append(
            figures.plot_curves(
                d / f"curves_{col}.png", grouped, sweep, col, f"objective from POIs worth {value}"
            )
        )
    facet_keys = {k for f in grouped for k, _ in f}
    if "env.layout.coupling" in facet_keys:
        pois = tables.pois_table(sweep, grouped)
        if pois:
            tables.write_csv(d / "final_pois.csv", pois, tables.POIS_FIELDS)
            csvs.append(d / "final_pois.csv")
        written.append(
            figures.plot_final_vs(
                d / "final_vs_coupling.png", grouped, "env.layout.coupling", sweep
            )
        )
    main = any("method" in dict(g) for groups in grouped.values() for g in groups)
    for facet, groups in grouped.items():
        suffix = "_" + "_".join(f"{k.split('.')[-1]}{v}" for k, v in facet) if facet else ""
        title = f"{sweep} {facet_label(facet)}".strip()
        p = figures.plot_trajectories(d / f"trajectories{suffix}.png", groups, title)
        if p:
            written.append(p)
        p = figures.plot_diagnostics(d / f"diagnostics{suffix}.png", groups, title)
        if p:
            written.append(p)
        if not main:
            continue
        for group, gruns in groups.items():
            run = min(gruns, key=lambda r: r.seed)
            tag = dict(group).get("method", "run")
            p = figures.plot_posterior_std(
                d / f"posterior_std_{tag}{suffix}.png", run, f"{title} {label(group)}".strip()
            )
            if p:
                written.append(p)
    _remove_stale(d, {*written, *csvs})
    return written


def _remove_stale(d: Path, keep: set[Path]) -> None:
    """Remove the files of the report's own names (:data:`REPORT_FILES`) in ``d`` that are not
    in ``keep`` (what this report wrote): an earlier report's figures of methods or facets a
    rerun sweep no longer has. Other files in ``d`` (another tool's tables, say) stay."""
    ours = {p for pattern in REPORT_FILES for p in d.glob(pattern) if p.is_file()}
    for stale in sorted(ours - keep):
        stale.unlink()
        print(
            f"egr-report: removed {stale} (an earlier report's; not written now)", file=sys.stderr
        )


def main(
    argv: list[str] | None = None,
    *,
    claims: Claims | None = None,
    prog: str = "egr-report",
    description: str | None = None,
    epilog: str = EXAMPLES,
    default_out: str = "results",
) -> int:
    """``egr-report``'s command line; a caller with :class:`Claims` (the paper's
    ``python -m paper.report``) passes them with its own name, help and default ``--out``."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description=description or __doc__.split("\n")[0],
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("roots", nargs="+", help="sweep directories (egr-train -m outputs)")
    parser.add_argument(
        "--out", default=default_out, help=f"output directory (default {default_out}/)"
    )
    parser.add_argument(
        "--allow-partial",
        action="store_true",
        help="include unfinished runs (their row counts shown in the tables)",
    )
    parser.add_argument(
        "--update",
        action="store_true",
        help="keep the other sweeps' tables, summary sections (and claims) of the report already "
        "in --out (report only the sweeps that were rerun)",
    )
    parser.add_argument(
        "--drop",
        action="append",
        default=[],
        metavar="SWEEP",
        help="with --update: a sweep of the report in --out not to keep (its claims rows, "
        "summary section and folder's report files go); repeat for several",
    )
    args = parser.parse_args(argv)
    try:
        done = report(args.roots, args.out, args.allow_partial, args.update, claims, args.drop)
    except ValueError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a full disk or a file made read-only while writing
        print(f"{prog}: error: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
        return 2
    print(
        f"{prog}: {done['runs']} runs ({len(done['skipped'])} skipped), sweeps "
        f"{done['sweeps']}, {len(done['figures'])} figures -> {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
