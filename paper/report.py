"""``python -m paper.report``: ``egr-report`` with the paper's claims.

The same tables and figures as ``egr-report`` (:mod:`egr_gp.report.cli`), plus ``claims.csv``
and ``claims.md``: every claim of :data:`paper.claims.PAPER_CLAIMS` whose sweep is present, with
its statistic, our number, its criterion and the verdict, and a section of them in
``summary.md``. ``make reproduce`` calls it after the sweeps; by hand:

    python -m paper.report multirun/reproduce/paper --out paper/results
    python -m paper.report multirun/reproduce/paper --out paper/results --update
"""

from __future__ import annotations

import sys
from typing import Any

from egr_gp.report import cli
from paper.claims import CLAIM_FIELDS, HISTORY, PAPER_CLAIMS, judge_claims

EXAMPLES = """examples:
  python -m paper.report multirun/reproduce/paper --out paper/results   # the paper profile
  python -m paper.report multirun/reproduce/paper --out paper/results --update  # rerun sweeps
                                       # only; the other sweeps' tables and claims stay
  python -m paper.report multirun/reproduce/paper --out paper/results --update --drop old_sweep
                                       # and a sweep the profile no longer has goes
  python -m paper.report multirun/reproduce/quick --out results/quick   # the quick profile

Bad or unfinished runs are named on stderr and in summary.md and left out of the statistics
(exit 2, nothing written, when no usable run is left).
"""


class PaperClaims:
    """The paper's claims as :class:`egr_gp.report.cli.Claims`."""

    fields = CLAIM_FIELDS

    def judge(self, by_sweep: dict[str, Any]) -> list[dict[str, str]]:
        return judge_claims(by_sweep)

    def order(self, rows: list[dict[str, str]]) -> list[dict[str, str]]:
        """``rows`` grouped by sweep in the order the sweeps first appear in PAPER_CLAIMS (a
        stable sort: within a sweep, the order judge_claims gave them)."""
        first: dict[str, int] = {}
        for i, c in enumerate(PAPER_CLAIMS):
            first.setdefault(c.sweep, i)
        return sorted(rows, key=lambda r: first.get(r["sweep"], len(first)))

    def document(self, table: list[str]) -> str:
        criteria = [f"- {c.generic_text()}: {c.criterion.description}" for c in PAPER_CLAIMS]
        body = table or ["(no sweep named uniform, concentric, ...)"]
        return "\n".join(
            ["# The paper's claims", "", HISTORY, "", "Criteria:", "", *dict.fromkeys(criteria)]
            + ["", *body, ""]
        )


def report(
    roots, out, allow_partial: bool = False, update: bool = False, drop=()
) -> dict[str, Any]:
    """:func:`egr_gp.report.cli.report` with the paper's claims."""
    return cli.report(roots, out, allow_partial, update, claims=PaperClaims(), drop=drop)


def main(argv: list[str] | None = None) -> int:
    return cli.main(
        argv,
        claims=PaperClaims(),
        prog="python -m paper.report",
        description="egr-report's tables and figures, and the paper's claims judged on them",
        epilog=EXAMPLES,
        default_out="paper/results",
    )


if __name__ == "__main__":
    sys.exit(main())
