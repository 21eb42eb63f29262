"""The analysis layer: reading sweeps of runs, statistics over seeds, tables and figures.

* :mod:`~egr_gp.report.runs`: finding runs on disk, their metrics, grouping by method and facet;
* :mod:`~egr_gp.report.stats`: statistics over seeds (CIs, tests, bootstrap ratios);
* :mod:`~egr_gp.report.tables`: final-score tables (CSV, Markdown);
* :mod:`~egr_gp.report.figures`: curves, trajectories, posterior-std maps;
* :mod:`~egr_gp.report.windows`: a sweep's metrics in windows of training;
* :mod:`~egr_gp.report.cli`: ``egr-report`` (and :class:`~egr_gp.report.cli.Claims`, the hook
  through which a caller judges claims of its own on the same runs).
"""

from egr_gp.report.cli import Claims, main, report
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
    "Claims",
    "Run",
    "compare",
    "curve_band",
    "facet_label",
    "final_table",
    "find_runs",
    "group_runs",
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
