"""The report layer: reading sweeps of runs and judging the paper's claims on them.

* :mod:`~egr_gp.report.runs`: finding runs on disk, their metrics, grouping by method and facet;
* :mod:`~egr_gp.report.stats`: statistics over seeds (CIs, tests, bootstrap ratios);
* :mod:`~egr_gp.report.tables`: final-score tables (CSV, Markdown);
* :mod:`~egr_gp.report.figures`: curves, trajectories, posterior-std maps;
* :mod:`~egr_gp.report.claims`: the paper's claims as data (statistic + criterion);
* :mod:`~egr_gp.report.cli`: ``egr-report``; :mod:`~egr_gp.report.reproduce`: ``egr-reproduce``.
"""

from egr_gp.report.claims import PAPER_CLAIMS, Claim, judge_claims
from egr_gp.report.cli import main, report
from egr_gp.report.runs import (
    METHOD_LABELS,
    Run,
    facet_label,
    find_runs,
    group_runs,
    label,
    reference_group,
    sweep_defaults,
    varying_keys,
)
from egr_gp.report.stats import compare, curve_band, mean_ci, ratio_ci, smooth
from egr_gp.report.tables import final_table, markdown_table

__all__ = [
    "METHOD_LABELS",
    "PAPER_CLAIMS",
    "Claim",
    "Run",
    "compare",
    "curve_band",
    "facet_label",
    "final_table",
    "find_runs",
    "group_runs",
    "judge_claims",
    "label",
    "main",
    "markdown_table",
    "mean_ci",
    "ratio_ci",
    "reference_group",
    "report",
    "smooth",
    "sweep_defaults",
    "varying_keys",
]
