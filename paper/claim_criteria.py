"""Criteria that turn a claim's :class:`~paper.claim_statistics.Measurement` into a
verdict: ``reproduced``, ``partly ...`` or ``not`` for the paper's claims; ``holds``, ``partly``
or ``fails`` for a calibration or a mechanism row (``labels``). Each has a ``description``, the
sentence ``claims.md`` prints, so the report states the rule the code applies."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from paper.claim_statistics import Measurement

# "explores the outer ring" needs the ring to bring at least this share of the objective at the
# peak (added after the first paper run: a significant but 2 % share is not what Fig. 6 shows)
EXPLORE_SHARE = 0.05


PAPER = ("reproduced", "partly", "not")
CHECK = ("holds", "partly", "fails")


class Criterion(Protocol):
    description: str

    def verdict(self, m: Measurement) -> str: ...


@dataclass(frozen=True)
class Beats:
    """``a`` beats ``b``: higher mean and Welch p < ``alpha`` (higher only: partly)."""

    alpha: float = 0.05
    labels: tuple[str, str, str] = PAPER

    @property
    def description(self) -> str:
        yes, partly, _ = self.labels
        return f"{yes}: higher mean with Welch p < {self.alpha:g}; {partly}: higher, p >= it"

    def verdict(self, m: Measurement) -> str:
        a, b, p = m.numbers["a"], m.numbers["b"], m.numbers["p"]
        yes, partly, no = self.labels
        if a > b and p < self.alpha:
            return yes
        return f"{partly} (not significant)" if a > b else no


@dataclass(frozen=True)
class AtLeast:
    """The number ``key`` at least ``full`` (reproduced) or ``partly``."""

    full: float
    partly: float | None = None
    key: str = "ratio"
    labels: tuple[str, str, str] = PAPER

    @property
    def description(self) -> str:
        text = f"{self.labels[0]}: {self.key} >= {self.full:g}"
        return text + (f"; {self.labels[1]}: >= {self.partly:g}" if self.partly is not None else "")

    def verdict(self, m: Measurement) -> str:
        x = m.numbers[self.key]
        yes, partly, no = self.labels
        if x >= self.full:  # nan compares False: an undefined ratio counts against the claim
            return yes
        return partly if self.partly is not None and x >= self.partly else no


@dataclass(frozen=True)
class AtMost:
    """The number ``key`` at most ``limit`` (``holds``), else ``fails``; nan fails."""

    limit: float
    key: str = "value"
    labels: tuple[str, str, str] = CHECK

    @property
    def description(self) -> str:
        return f"{self.labels[0]}: {self.key} <= {self.limit:g}"

    def verdict(self, m: Measurement) -> str:
        return self.labels[0] if m.numbers[self.key] <= self.limit else self.labels[2]


@dataclass(frozen=True)
class Beyond:
    """A per-seed mean beyond ``threshold`` (above it, or below it with ``below``): ``holds``
    when the whole 95 % CI is, ``partly (not significant)`` when only the mean is."""

    threshold: float
    below: bool = False
    labels: tuple[str, str, str] = CHECK

    @property
    def description(self) -> str:
        side = "below" if self.below else "above"
        yes, partly, _ = self.labels
        return f"{yes}: the 95 % CI {side} {self.threshold:g}; {partly}: only the mean"

    def verdict(self, m: Measurement) -> str:
        n = m.numbers
        sign = -1.0 if self.below else 1.0
        edge = n["hi"] if self.below else n["lo"]
        yes, partly, no = self.labels
        if sign * (edge - self.threshold) > 0:  # nan (one seed) compares False
            return yes
        return f"{partly} (not significant)" if sign * (n["mean"] - self.threshold) > 0 else no


@dataclass(frozen=True)
class ShareBelow:
    """``a``'s share below ``limit``."""

    limit: float = 0.5

    @property
    def description(self) -> str:
        return f"reproduced: the share < {self.limit:g}"

    def verdict(self, m: Measurement) -> str:
        return "reproduced" if m.numbers["a"] < self.limit else "not"


@dataclass(frozen=True)
class ShareAbove:
    """``a``'s share above ``limit``; partly if only above ``b``'s share."""

    limit: float = 0.5

    @property
    def description(self) -> str:
        return f"reproduced: the share > {self.limit:g}; partly: above the reference method's"

    def verdict(self, m: Measurement) -> str:
        a = m.numbers["a"]
        if a > self.limit:
            return "reproduced"
        return "partly" if a > m.numbers.get("b", np.inf) else "not"


@dataclass(frozen=True)
class ExploresAndReturns:
    """Peak share of ``a`` above ``b``'s (Welch p < 0.05) and at least ``min_share``, and ``a``'s
    final share below half its peak."""

    min_share: float = EXPLORE_SHARE
    alpha: float = 0.05

    @property
    def description(self) -> str:
        return (
            f"reproduced: peak share above the reference's (Welch p < {self.alpha:g}), at least "
            f"{self.min_share:g} (else 'partly (small)'), and the final share below half the peak;"
            " partly: one of the two"
        )

    def verdict(self, m: Measurement) -> str:
        n = m.numbers
        explored = n["peak_a"] > n["peak_b"] and n["p"] < self.alpha
        came_back = n["final_a"] < 0.5 * n["peak_a"]
        if explored and came_back:
            return "reproduced" if n["peak_a"] >= self.min_share else "partly (small)"
        if explored or (n["peak_a"] > n["peak_b"] and came_back):
            return "partly"
        return "not"


@dataclass(frozen=True)
class EveryFacet:
    """Every facet's ratio ``<= at_most`` (or ``>= at_least``), facets above ``beyond`` only;
    ``key="lo"``: the lower end of each facet's interval instead of its mean."""

    at_most: float | None = None
    at_least: float | None = None
    beyond: float | None = None
    key: str = "ratios"
    labels: tuple[str, str, str] = PAPER
    expected: tuple[float, ...] | None = None  # facets that must all be measured (else: fails)

    @property
    def description(self) -> str:
        op = f"<= {self.at_most:g}" if self.at_most is not None else f">= {self.at_least:g}"
        where = f" beyond coupling {self.beyond:g}" if self.beyond is not None else ""
        what = "every ratio" if self.key == "ratios" else f"every coupling's {self.key}"
        text = f"{self.labels[0]}: {what}{where} {op}; {self.labels[1]}: some"
        if self.expected is not None:
            text += f"; couplings {', '.join(f'{c:g}' for c in self.expected)} all measured"
        return text

    def verdict(self, m: Measurement) -> str:
        beyond, (yes, partly, no) = self.beyond, self.labels
        values = m.numbers[self.key]
        missing = [c for c in self.expected or () if c not in values]
        if missing:
            return f"{no} (couplings {', '.join(f'{c:g}' for c in missing)} not measured)"
        ratios = {c: r for c, r in values.items() if beyond is None or c > beyond}
        if not ratios:
            return no
        ok = [  # nan compares False: an undefined ratio counts against the claim
            r <= self.at_most if self.at_most is not None else r >= self.at_least
            for r in ratios.values()
        ]
        if all(ok):
            return yes
        return f"{partly} ({sum(ok)} of {len(ok)} couplings)" if any(ok) else no


@dataclass(frozen=True)
class BothAtLeast:
    """Both measured ratios (at one facet) at least ``full`` (partly: both >= ``partly``)."""

    full: float = 0.9
    partly: float = 0.7

    @property
    def description(self) -> str:
        return f"reproduced: both ratios >= {self.full:g}; partly: both >= {self.partly:g}"

    def verdict(self, m: Measurement) -> str:
        r = [next(iter(x["ratios"].values())) for x in (m.numbers["first"], m.numbers["second"])]
        if min(r) >= self.full:
            return "reproduced"
        return "partly" if min(r) >= self.partly else "not"
