"""The paper's claims as data: each declares its sweep, the statistic that tests it and the
criterion that turns the statistic into a verdict, once.

A :class:`Claim` is ``(sweep, text, statistic, criterion)``: statistics are in
:mod:`egr_gp.report.claim_statistics`, criteria in :mod:`egr_gp.report.claim_criteria`, and both
carry the ``description`` that ``claims.md`` prints, so the criteria in the report are the ones
the code applies. :data:`PAPER_CLAIMS` is the list judged by ``egr-report``; a new claim is one
entry.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from egr_gp.report.claim_criteria import (
    AtLeast,
    Beats,
    BothAtLeast,
    Criterion,
    EveryFacet,
    ExploresAndReturns,
    ShareAbove,
    ShareBelow,
)
from egr_gp.report.claim_statistics import (
    Both,
    FinalScores,
    Grouped,
    PeakShare,
    RatioPerFacet,
    ScoreRatio,
    Statistic,
    ValueShare,
)
from egr_gp.report.runs import METHOD_LABELS

EGR = ("egr_exact", "egr_sparse")

HISTORY = (
    "Criteria were written before the paper profile was first run, except: the 5 % magnitude "
    "floor of 'explores the outer ring' (added after the first run showed a significant but 2 % "
    "share) and the coupling-2 row (from the text of sec. 6.3, added after the first look). A "
    "ratio whose D++ mean is 0 is undefined (nan) and counts against the claim."
)


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and how it is judged (see the module docstring).

    ``text`` may hold ``{a}`` / ``{b}``: the labels of the methods the statistic used.
    """

    sweep: str
    text: str
    statistic: Statistic
    criterion: Criterion

    def judge(self, grouped: Grouped) -> list[dict[str, str]]:
        rows = []
        for m in self.statistic.measure(grouped):
            labels = {k: METHOD_LABELS.get(v, v) for k, v in m.methods.items()}
            rows.append(
                {
                    "sweep": self.sweep,
                    "claim": self.text.format(**labels),
                    "statistic": self.statistic.description,
                    "value": m.text,
                    "verdict": self.criterion.verdict(m),
                    "criterion": self.criterion.description,
                }
            )
        return rows


def _uniform_claims(sweep: str, where: str) -> list[Claim]:
    out = []
    for egr in EGR:
        out += [
            Claim(
                sweep,
                f"{where}: {{a}} significantly beats the NN baseline",
                FinalScores(egr, "nn"),
                Beats(),
            ),
            Claim(
                sweep,
                f"{where}: {{a}} is comparable to D++ with the functional form",
                ScoreRatio(egr, "dpp"),
                AtLeast(0.9, 0.7),
            ),
        ]
    return out


PAPER_CLAIMS: list[Claim] = [
    *_uniform_claims("uniform", "uniform, coupling 3"),
    Claim(
        "concentric",
        "concentric: D++ settles on the inner ring",
        ValueShare("dpp", 15),
        ShareBelow(0.5),
    ),
    Claim(
        "concentric",
        "concentric: {a} leaves the inner ring for the outer ring",
        ValueShare(EGR, 15, b="dpp"),
        ShareAbove(0.5),
    ),
    Claim("concentric", "concentric: {a} ends ahead of D++", FinalScores(EGR, "dpp"), Beats()),
    Claim(
        "concentric_reversed",
        "concentric reversed: {a} explores the (low-value) outer ring and comes back",
        PeakShare(EGR, "dpp", 5),
        ExploresAndReturns(),
    ),
    Claim(
        "coupling_sweep",
        "coupling sweep: the NN baseline fails beyond coupling 2",
        RatioPerFacet("nn", "dpp"),
        EveryFacet(at_most=0.5, beyond=2),
    ),
    Claim(
        "coupling_sweep",
        "coupling sweep: {a} stays close to the upper bound up to coupling 9",
        RatioPerFacet(EGR, "dpp"),
        EveryFacet(at_least=0.8),
    ),
    Claim(
        "coupling_sweep",
        "coupling sweep: at coupling 2 {a} and the NN baseline are comparable to D++",
        Both(RatioPerFacet(EGR, "dpp", only=(2,)), RatioPerFacet("nn", "dpp", only=(2,))),
        BothAtLeast(0.9, 0.7),
    ),
]

CLAIM_FIELDS = ["sweep", "claim", "statistic", "value", "verdict", "criterion"]


def judge_claims(
    by_sweep: dict[str, Grouped], claims: Sequence[Claim] = PAPER_CLAIMS
) -> list[dict[str, str]]:
    """Every claim whose sweep is present, judged: rows of :data:`CLAIM_FIELDS`."""
    return [row for c in claims if c.sweep in by_sweep for row in c.judge(by_sweep[c.sweep])]
