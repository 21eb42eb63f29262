"""Statistics that test the paper's claims: each measures a sweep's grouped runs and returns
:class:`Measurement` rows (numbers for a criterion, a line of text for the table).

A method argument is a method name or a tuple of them, the first present in the sweep being used
(EGR with the exact GP where it was run, else the sparse GP).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from egr_gp.report.runs import METHOD_LABELS, Run, per_seed
from egr_gp.report.stats import compare, mean_ci, ratio_ci, smooth
from egr_gp.training import metrics as M

Groups = dict[tuple, list[Run]]
Grouped = dict[tuple, Groups]
Methods = str | tuple[str, ...]


@dataclass
class Measurement:
    """What a statistic found: ``numbers`` for the criterion, ``text`` for the table."""

    numbers: dict[str, Any]
    text: str
    methods: dict[str, str] = field(default_factory=dict)  # role -> method used


class Statistic(Protocol):
    description: str

    def measure(self, grouped: Grouped) -> list[Measurement]: ...


def _pick(groups: Groups, methods: Methods) -> tuple[str, list[Run]] | None:
    for m in (methods,) if isinstance(methods, str) else methods:
        for g, runs in groups.items():
            if dict(g).get("method") == m:
                return m, runs
    return None


def _ci(x) -> str:
    m, lo, hi = mean_ci(x)
    return f"{m:.3f} [{lo:.3f}, {hi:.3f}]"


def _shares(runs: list[Run], column: str) -> dict[str, np.ndarray] | None:
    """Per seed: the share of the objective from ``column``'s POIs over the last 10 % (final)
    and its peak over training (10-iteration moving average)."""
    if column not in runs[0].metrics:
        return None
    final, peak = [], []
    for r in runs:
        share = r.metrics[column] / np.maximum(r.metrics[M.OBJECTIVE], 1e-9)
        final.append(r.final(column) / max(r.final(), 1e-9))
        peak.append(float(smooth(share, 10)[5:].max()) if len(share) > 5 else float(share.max()))
    return {"final": np.array(final), "peak": np.array(peak)}


def _facet_value(facet: tuple, key: str) -> float:
    return float(dict(facet).get(key, "nan"))


@dataclass(frozen=True)
class FinalScores:
    """Final scores of method ``a`` against ``b`` (per facet): means, 95 % CIs, Welch p. With
    ``column``, that metric instead of the objective (``overall``: its mean over every
    iteration rather than the last 10 %)."""

    a: Methods
    b: Methods
    description: str = "final score, mean [95 % CI], Welch p"
    column: str = M.OBJECTIVE
    overall: bool = False

    def measure(self, grouped: Grouped) -> list[Measurement]:
        out = []
        for groups in grouped.values():
            pa, pb = _pick(groups, self.a), _pick(groups, self.b)
            if pa is None or pb is None:
                continue
            sa, sb = (per_seed(p[1], self.column, self.overall) for p in (pa, pb))
            if np.isnan(sa).all() or np.isnan(sb).all():
                continue
            sa, sb = sa[~np.isnan(sa)], sb[~np.isnan(sb)]
            p, _ = compare(sa, sb)
            la, lb = (METHOD_LABELS.get(x[0], x[0]) for x in (pa, pb))
            out.append(
                Measurement(
                    {"a": float(sa.mean()), "b": float(sb.mean()), "p": p},
                    f"{la} {_ci(sa)} vs {lb} {_ci(sb)}, p = {p:.2g}, n = {len(sa)}/{len(sb)}",
                    {"a": pa[0], "b": pb[0]},
                )
            )
        return out


@dataclass(frozen=True)
class ScoreRatio:
    """Ratio of final scores ``a / b`` with a bootstrap 95 % CI, and Welch's p."""

    a: Methods
    b: Methods
    description: str = "ratio of final scores [bootstrap 95 % CI], Welch p"

    def measure(self, grouped: Grouped) -> list[Measurement]:
        out = []
        for groups in grouped.values():
            pa, pb = _pick(groups, self.a), _pick(groups, self.b)
            if pa is None or pb is None:
                continue
            sa, sb = per_seed(pa[1]), per_seed(pb[1])
            r, lo, hi = ratio_ci(sa, sb)
            p, _ = compare(sa, sb)
            out.append(
                Measurement(
                    {"ratio": r, "lo": lo, "hi": hi},
                    f"{r:.2f} [{lo:.2f}, {hi:.2f}], p = {p:.2g}",
                    {"a": pa[0], "b": pb[0]},
                )
            )
        return out


@dataclass(frozen=True)
class ValueShare:
    """The share of ``a``'s final objective from the POIs worth ``value`` (mean [95 % CI]);
    with ``b``, also ``b``'s mean share (for "more than b")."""

    a: Methods
    value: float
    b: Methods | None = None
    description: str = "share of the final objective from the POIs worth {value:g}, mean [95 % CI]"

    def __post_init__(self):
        object.__setattr__(self, "description", self.description.format(value=self.value))

    def measure(self, grouped: Grouped) -> list[Measurement]:
        column = M.objective_value_column(self.value)
        out = []
        for groups in grouped.values():
            pa = _pick(groups, self.a)
            pb = _pick(groups, self.b) if self.b is not None else None
            if pa is None or (self.b is not None and pb is None):
                continue
            sa = _shares(pa[1], column)
            sb = _shares(pb[1], column) if pb is not None else None
            if sa is None or (pb is not None and sb is None):
                continue
            numbers = {"a": float(sa["final"].mean())}
            methods = {"a": pa[0]}
            if sb is not None:
                numbers["b"], methods["b"] = float(sb["final"].mean()), pb[0]
            out.append(Measurement(numbers, _ci(sa["final"]), methods))
        return out


@dataclass(frozen=True)
class PeakShare:
    """The peak over training (10-iteration average) of the share of the objective from the POIs
    worth ``value``, ``a`` against ``b`` (Welch p), and ``a``'s final share."""

    a: Methods
    b: Methods
    value: float
    description: str = (
        "peak over training (10-iteration average) of the share of the objective from the POIs "
        "worth {value:g}, a vs b (Welch p), and a's final share"
    )

    def __post_init__(self):
        object.__setattr__(self, "description", self.description.format(value=self.value))

    def measure(self, grouped: Grouped) -> list[Measurement]:
        column = M.objective_value_column(self.value)
        out = []
        for groups in grouped.values():
            pa, pb = _pick(groups, self.a), _pick(groups, self.b)
            if pa is None or pb is None:
                continue
            sa, sb = _shares(pa[1], column), _shares(pb[1], column)
            if sa is None or sb is None:
                continue
            p, _ = compare(sa["peak"], sb["peak"])
            pe, pd_, fe = sa["peak"].mean(), sb["peak"].mean(), sa["final"].mean()
            out.append(
                Measurement(
                    {"peak_a": float(pe), "peak_b": float(pd_), "p": p, "final_a": float(fe)},
                    f"peak {pe:.3f} vs {pd_:.3f} (p = {p:.2g}); final {fe:.3f}",
                    {"a": pa[0], "b": pb[0]},
                )
            )
        return out


@dataclass(frozen=True)
class RatioPerFacet:
    """Ratios of final scores ``a / b`` per value of the facet ``key`` (bootstrap 95 % CIs);
    ``only``: the facet values to keep (None: all)."""

    a: Methods
    b: Methods
    key: str = "env.layout.coupling"
    only: tuple[float, ...] | None = None
    description: str = "ratio of final scores a / b per coupling [bootstrap 95 % CI]"
    keep_infinite: bool = False  # a b of exactly 0 below a: inf (the coupling calibration's rule)

    def measure(self, grouped: Grouped) -> list[Measurement]:
        ratios, methods = [], {}
        for facet, groups in grouped.items():
            c = _facet_value(facet, self.key)
            if self.only is not None and c not in self.only:
                continue
            pa, pb = _pick(groups, self.a), _pick(groups, self.b)
            if pa is None or pb is None:
                continue
            sa, sb = per_seed(pa[1]), per_seed(pb[1])
            ratios.append((c, ratio_ci(sa, sb, keep_infinite=self.keep_infinite)))
            methods = {"a": pa[0], "b": pb[0]}
        return _per_facet(ratios, methods)


@dataclass(frozen=True)
class ColumnPerFacet:
    """Method ``a``'s ``column`` (minus ``minus``, paired per run) per value of the facet
    ``key``: one number per seed (its final value, last 10 %, or with ``overall`` its mean over
    every iteration, blanks skipped), mean and 95 % t interval (numbers ``ratios``: the means,
    ``lo``: the lower ends, ``hi`` the upper, by facet value, as :class:`RatioPerFacet`'s)."""

    a: Methods
    column: str = M.POIS_OBSERVED
    key: str = "env.layout.coupling"
    description: str = ""
    minus: str | None = None
    overall: bool = False

    def __post_init__(self):
        if not self.description:
            what = self.column + (f" - {self.minus}" if self.minus else "")
            when = "mean over training" if self.overall else "final (last 10 %)"
            text = f"{what}, {when}, per seed: mean [95 % t CI] per coupling"
            object.__setattr__(self, "description", text)

    def measure(self, grouped: Grouped) -> list[Measurement]:
        rows, methods = [], {}
        for facet, groups in grouped.items():
            pa = _pick(groups, self.a)
            if pa is None:
                continue
            x = per_seed(pa[1], self.column, self.overall)
            if self.minus is not None:
                x = x - per_seed(pa[1], self.minus, self.overall)
            x = x[~np.isnan(x)]
            if x.size:
                rows.append((_facet_value(facet, self.key), mean_ci(x)))
                methods = {"a": pa[0]}
        return _per_facet(rows, methods)


def _per_facet(rows: list[tuple[float, tuple[float, float, float]]], methods) -> list:
    """One measurement of ``(facet value, (value, lo, hi))`` rows, by facet value: numbers
    ``ratios`` (the values), ``lo`` and ``hi`` (the interval's ends); none without rows."""
    if not rows:
        return []
    rows = sorted(rows)
    text = ", ".join(f"c{c:g}: {v:.2f} [{lo:.2f}, {hi:.2f}]" for c, (v, lo, hi) in rows)
    numbers = {
        "ratios": {c: r[0] for c, r in rows},
        "lo": {c: r[1] for c, r in rows},
        "hi": {c: r[2] for c, r in rows},
    }
    return [Measurement(numbers, text, methods)]


@dataclass(frozen=True)
class Both:
    """Two statistics measured together (their numbers as ``first`` and ``second``)."""

    first: Statistic
    second: Statistic
    description: str = ""

    def __post_init__(self):
        if not self.description:
            text = f"{self.first.description}; and {self.second.description}"
            object.__setattr__(self, "description", text)

    def measure(self, grouped: Grouped) -> list[Measurement]:
        a, b = self.first.measure(grouped), self.second.measure(grouped)
        return [
            Measurement(
                {"first": x.numbers, "second": y.numbers},
                f"{x.text}; {y.text}",
                x.methods,
            )
            for x, y in zip(a, b, strict=False)
        ]


@dataclass(frozen=True)
class IterationZero:
    """``column`` at iteration 0 (the untrained policies), per facet: the mean over every run of
    the sweep (all methods share a seed's world and initial policies) and the largest seed mean."""

    column: str = M.POIS_OBSERVED
    description: str = (
        "{column} at iteration 0 (untrained policies): mean over every run, and the worst seed"
    )

    def __post_init__(self):
        object.__setattr__(self, "description", self.description.format(column=self.column))

    def measure(self, grouped: Grouped) -> list[Measurement]:
        out = []
        for groups in grouped.values():
            by_seed: dict[int | None, list[float]] = {}
            for runs in groups.values():
                for r in runs:
                    if self.column in r.metrics and len(r.metrics[self.column]):
                        by_seed.setdefault(r.seed, []).append(float(r.metrics[self.column][0]))
            if not by_seed:
                continue
            seed_means = {s: float(np.mean(v)) for s, v in by_seed.items()}
            value = float(np.mean([x for v in by_seed.values() for x in v]))
            worst = max(seed_means, key=seed_means.get)
            out.append(
                Measurement(
                    {"value": value, "max": seed_means[worst]},
                    f"{value:.4f} over {sum(map(len, by_seed.values()))} runs "
                    f"({len(by_seed)} seeds); worst seed {worst}: {seed_means[worst]:.4f}",
                )
            )
        return out


@dataclass(frozen=True)
class ColumnMean:
    """Method ``a``'s ``column`` (minus ``minus``, paired per run), one number per seed (its mean
    over every iteration with ``overall``, else over the last 10 %): mean and 95 % CI."""

    a: Methods
    column: str
    minus: str | None = None
    overall: bool = True
    description: str = ""

    def __post_init__(self):
        if not self.description:
            what = self.column + (f" - {self.minus}" if self.minus else "")
            when = "mean over training" if self.overall else "final (last 10 %)"
            text = f"{what}, {when}, per seed: mean [95 % CI]"
            object.__setattr__(self, "description", text)

    def measure(self, grouped: Grouped) -> list[Measurement]:
        out = []
        for groups in grouped.values():
            pa = _pick(groups, self.a)
            if pa is None:
                continue
            x = per_seed(pa[1], self.column, self.overall)
            if self.minus is not None:
                x = x - per_seed(pa[1], self.minus, self.overall)
            x = x[~np.isnan(x)]
            if not x.size:
                continue
            m, lo, hi = mean_ci(x)
            out.append(
                Measurement(
                    {"mean": m, "lo": lo, "hi": hi},
                    f"{m:.3f} [{lo:.3f}, {hi:.3f}], n = {x.size}",
                    {"a": pa[0]},
                )
            )
        return out
