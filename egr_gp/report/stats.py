"""Statistics over seeds (one number per seed: seeds are the unit of replication).

* :func:`mean_ci`: the mean and its 95 % Student t interval;
* :func:`compare`: Welch's t-test and the Mann-Whitney U test;
* :func:`ratio_ci`: a ratio of means with a percentile-bootstrap interval (2000 resamples, fixed
  seed);
* :func:`curve_band`, :func:`smooth`: per-iteration means with bands, and a trailing average.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from egr_gp.report.runs import Run
from egr_gp.training import metrics as M

BOOTSTRAP = 2000


def mean_ci(values: np.ndarray | list[float]) -> tuple[float, float, float]:
    """Mean and the 95 % Student t interval ``(mean, lo, hi)``; the interval is nan for n < 2."""
    x = np.asarray(values, dtype=float)
    m = float(x.mean())
    if x.size < 2:
        return m, math.nan, math.nan
    half = float(stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return m, m - half, m + half


def compare(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Two-sided p-values ``(Welch t-test, Mann-Whitney U)`` of samples a vs b (nan if n < 2)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.size < 2 or b.size < 2:
        return math.nan, math.nan
    if np.ptp(np.concatenate([a, b])) == 0:
        return 1.0, 1.0
    welch = float(stats.ttest_ind(a, b, equal_var=False).pvalue)
    mwu = float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)
    return welch, mwu


def ratio_ci(
    a: np.ndarray, b: np.ndarray, seed: int = 0, *, keep_infinite: bool = False
) -> tuple[float, float, float]:
    """``mean(a) / mean(b)`` and its 95 % percentile-bootstrap interval over seeds (each
    sample resampled independently). Resamples with ``mean(b) = 0`` are dropped; with
    ``keep_infinite`` one with ``mean(b) = 0 < mean(a)`` counts as ``+inf`` (only 0 / 0 is
    dropped, the ratio itself is ``inf`` then) and the percentiles take the order statistic at
    or below (no interpolation with infinities): the coupling calibration's rule for a D that
    scores exactly 0."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        if keep_infinite:
            r = float(a.mean() / b.mean()) if (a.mean(), b.mean()) != (0, 0) else math.nan
        else:
            r = float(a.mean() / b.mean()) if b.mean() != 0 else math.nan
    if a.size < 2 or b.size < 2:
        return r, math.nan, math.nan
    rng = np.random.default_rng(seed)
    ra = a[rng.integers(0, a.size, (BOOTSTRAP, a.size))].mean(1)
    rb = b[rng.integers(0, b.size, (BOOTSTRAP, b.size))].mean(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        boot = ra / rb
    boot = boot[~np.isnan(boot)] if keep_infinite else boot[np.isfinite(boot)]
    if boot.size == 0:
        return r, math.nan, math.nan
    method = "lower" if keep_infinite else "linear"
    lo, hi = np.percentile(boot, [2.5, 97.5], method=method)
    return r, float(lo), float(hi)


def curve_band(runs: list[Run], column: str = M.OBJECTIVE) -> tuple[np.ndarray, ...]:
    """Per-iteration mean and 95 % t band over seeds: ``(iterations, mean, lo, hi)``, truncated
    to the shortest run; blank values (nan) are left out of each iteration's statistics."""
    n = min(len(r.metrics[column]) for r in runs)
    y = np.stack([r.metrics[column][:n] for r in runs])
    count = (~np.isnan(y)).sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, np.nansum(y, 0) / np.maximum(count, 1), np.nan)
        if len(runs) < 2:
            return np.arange(n), mean, mean, mean
        dev = np.where(np.isnan(y), 0.0, y - mean)
        sd = np.sqrt((dev**2).sum(0) / np.maximum(count - 1, 1))
        t = stats.t.ppf(0.975, np.maximum(count - 1, 1))
        half = np.where(count > 1, t * sd / np.sqrt(np.maximum(count, 1)), 0.0)
    return np.arange(n), mean, mean - half, mean + half


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (the first values average what exists; blanks left out)."""
    if window <= 1:
        return y
    y = np.asarray(y, dtype=float)
    ok = ~np.isnan(y)
    c = np.cumsum(np.insert(np.where(ok, y, 0.0), 0, 0.0))
    k = np.cumsum(np.insert(ok.astype(float), 0, 0.0))
    end = np.arange(1, len(y) + 1)
    start = np.maximum(0, end - window)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(k[end] > k[start], (c[end] - c[start]) / (k[end] - k[start]), np.nan)
