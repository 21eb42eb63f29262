"""Final-score tables: one row per (facet, group) with the mean over seeds, its 95 % interval,
the evaluation objective and the tests against the reference group; as CSV and as Markdown."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from egr_gp.report import run_files
from egr_gp.report.runs import Run, facet_label, label, per_seed, reference_group
from egr_gp.report.stats import compare, mean_ci
from egr_gp.training import metrics as M

TABLE_FIELDS = [
    "sweep",
    "facet",
    "group",
    "seeds",
    "final_mean",
    "final_ci_lo",
    "final_ci_hi",
    "eval_mean",
    "reference",
    "p_welch",
    "p_mannwhitney",
    "partial",
]


# final_pois.csv (a coupling sweep): POIs observed per episode at the end of training
POIS_FIELDS = ["sweep", "facet", "group", "seeds", "pois_observed_final", "ci_lo", "ci_hi"]

# where POI values differ: the share of the final objective from the POIs worth v
SHARE_PREFIX = "share_value"


def final_table(
    sweep: str,
    grouped: dict[tuple, dict[tuple, list[Run]]],
    defaults: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """One row per (facet, group): final score with CI, evaluation objective, tests vs reference
    (:func:`~egr_gp.report.runs.reference_group`; ``defaults``: the sweep's reference values)."""
    rows = []
    for facet, groups in grouped.items():
        ref = reference_group(groups, defaults)
        ref_scores = np.array([r.final() for r in groups[ref]]) if ref else None
        for group, runs in groups.items():
            scores = np.array([r.final() for r in runs])
            m, lo, hi = mean_ci(scores)
            evals = [e for e in (_eval_objective(r) for r in runs) if e is not None]
            if ref is not None and group != ref:
                p_t, p_u = compare(scores, ref_scores)
            else:
                p_t = p_u = math.nan
            rows.append(
                {
                    "sweep": sweep,
                    "facet": facet_label(facet),
                    "group": label(group),
                    "seeds": len(runs),
                    "final_mean": m,
                    "final_ci_lo": lo,
                    "final_ci_hi": hi,
                    "eval_mean": float(np.mean(evals)) if evals else math.nan,
                    "reference": label(ref) if ref is not None and group != ref else "",
                    "p_welch": p_t,
                    "p_mannwhitney": p_u,
                    "partial": "; ".join(f"seed {r.seed}: {r.partial}" for r in runs if r.partial),
                    **_value_shares(runs),
                }
            )
    return rows


def pois_table(sweep: str, grouped: dict[tuple, dict[tuple, list[Run]]]) -> list[dict[str, Any]]:
    """One row per (facet, group): the POIs observed per episode over the last 10 % of
    iterations (:meth:`Run.final` of ``pois_observed``, one number per seed), mean and 95 % t
    interval over seeds (:data:`POIS_FIELDS`); empty when the runs have no such column."""
    rows = []
    for facet, groups in grouped.items():
        for group, runs in groups.items():
            if not all(M.POIS_OBSERVED in r.metrics for r in runs):
                continue
            m, lo, hi = mean_ci([r.final(M.POIS_OBSERVED) for r in runs])
            rows.append(
                {
                    "sweep": sweep,
                    "facet": facet_label(facet),
                    "group": label(group),
                    "seeds": len(runs),
                    "pois_observed_final": m,
                    "ci_lo": lo,
                    "ci_hi": hi,
                }
            )
    return rows


def _value_shares(runs: list[Run]) -> dict[str, float]:
    """Where POI values differ (the rings): the mean share of the final objective from each
    value, ``share_value15`` etc. (mean over seeds of each seed's share)."""
    cols = M.value_columns(runs[0].metrics)
    return {
        f"{SHARE_PREFIX}{v}": float(np.mean([r.final(c) / max(r.final(), 1e-9) for r in runs]))
        for c, v in cols.items()
    }


def share_columns(rows: list[dict[str, Any]]) -> list[str]:
    """The ``share_value*`` columns present in ``rows``, by value."""
    found = {k for row in rows for k in row if k.startswith(SHARE_PREFIX)}
    return sorted(found, key=lambda k: float(k.removeprefix(SHARE_PREFIX)))


def _eval_objective(run: Run) -> float | None:
    """The run's evaluation objective; None (and the file named) for a bad or non-finite one."""
    try:
        return run_files.evaluation_objective(run.path)
    except run_files.RunFileError as e:
        run_files.skip(e)
        return None


def write_csv(path: Path, rows: list[dict[str, Any]], fields: list[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for row in rows:
            w.writerow({k: _fmt(row.get(k)) for k in fields})


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.4g}"
    return v


def markdown_table(rows: list[dict[str, Any]]) -> str:
    shares = share_columns(rows)
    head = "| facet | group | seeds | final score (95 % CI) | eval | vs | p (Welch) | p (MWU) |"
    head += "".join(f" share of G from POIs worth {k.removeprefix(SHARE_PREFIX)} |" for k in shares)
    partial = any(r.get("partial") for r in rows)
    head += " unfinished runs kept |" if partial else ""
    lines = [head, "|" + "---|" * (8 + len(shares) + partial)]
    for r in rows:
        ci = (
            f"{r['final_mean']:.3f} [{r['final_ci_lo']:.3f}, {r['final_ci_hi']:.3f}]"
            if not math.isnan(r["final_ci_lo"])
            else f"{r['final_mean']:.3f}"
        )
        lines.append(
            f"| {r['facet'] or '-'} | {r['group']} | {r['seeds']} | {ci} | "
            f"{_fmt(r['eval_mean'])} | {r['reference'] or '-'} | {_pfmt(r['p_welch'])} | "
            f"{_pfmt(r['p_mannwhitney'])} |"
            + "".join(f" {r.get(k, math.nan):.2f} |" for k in shares)
            + (f" {r.get('partial') or '-'} |" if partial else "")
        )
    return "\n".join(lines)


def _pfmt(p: float) -> str:
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return "-"
    return f"{p:.2g}"


def diagnostic_table(
    sweep: str, grouped: dict[tuple, dict[tuple, list[Run]]]
) -> list[dict[str, Any]]:
    """One row per (facet, group) of runs with ``trainer.diagnostics``: each ``diag_*`` column's
    mean over training (every iteration, blanks left out; the mechanism rows of the claims use
    the same), one number per seed, then the mean over seeds with its 95 % interval."""
    rows = []
    for facet, groups in grouped.items():
        for group, runs in groups.items():
            if not any(M.DIAG_GRAD_COSINE in r.metrics for r in runs):
                continue
            row: dict[str, Any] = {
                "sweep": sweep,
                "facet": facet_label(facet),
                "group": label(group),
            }
            for column in M.DIAG_COLUMNS:
                finals = per_seed(runs, column, overall=True)
                finals = finals[~np.isnan(finals)]
                if finals.size:
                    m, lo, hi = mean_ci(finals)
                else:
                    m = lo = hi = math.nan
                row[column], row[f"{column}_lo"], row[f"{column}_hi"] = m, lo, hi
            rows.append(row)
    return rows


DIAGNOSTIC_FIELDS = ["sweep", "facet", "group"] + [
    f"{c}{suffix}" for c in M.DIAG_COLUMNS for suffix in ("", "_lo", "_hi")
]


def diagnostic_markdown(rows: list[dict[str, Any]]) -> str:
    """The diagnostics as a Markdown table: mean [95 % CI] of each column."""
    short = [c.removeprefix("diag_") for c in M.DIAG_COLUMNS]
    lines = [
        "| facet | group | " + " | ".join(short) + " |",
        "|" + "---|" * (2 + len(short)),
    ]
    for r in rows:
        cells = []
        for c in M.DIAG_COLUMNS:
            if math.isnan(r[c]):
                cells.append("-")
            elif math.isnan(r[f"{c}_lo"]):
                cells.append(f"{r[c]:.3f}")
            else:
                cells.append(f"{r[c]:.3f} [{r[f'{c}_lo']:.3f}, {r[f'{c}_hi']:.3f}]")
        lines.append(f"| {r['facet'] or '-'} | {r['group']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
