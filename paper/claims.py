"""The paper's claims as data: each declares its sweep, the statistic that tests it and the
criterion that turns the statistic into a verdict, once.

A :class:`Claim` is ``(sweep, text, statistic, criterion)``: statistics are in
:mod:`paper.claim_statistics`, criteria in :mod:`paper.claim_criteria`, and both
carry the ``description`` that ``claims.md`` prints, so the criteria in the report are the ones
the code applies. :data:`PAPER_CLAIMS` is the list judged by ``egr-report``; a new claim is one
entry.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from egr_gp.report.runs import METHOD_LABELS
from egr_gp.training import metrics as M
from paper.calibration import (
    MARGIN_FROM_COUPLING,
    MAX_UNTRAINED_POIS,
    MIN_FINAL_POIS,
    MIN_RATIO_LOWER_END,
)
from paper.claim_criteria import (
    CHECK,
    AtLeast,
    AtMost,
    Beats,
    Beyond,
    BothAtLeast,
    Criterion,
    EveryFacet,
    ExploresAndReturns,
    ShareAbove,
    ShareBelow,
)
from paper.claim_statistics import (
    Both,
    ColumnMean,
    ColumnPerFacet,
    FinalScores,
    Grouped,
    IterationZero,
    PeakShare,
    RatioPerFacet,
    ScoreRatio,
    Statistic,
    ValueShare,
)

EGR = ("egr_exact", "egr_sparse")
# the learned models the credit rows judge: EGR as the paper writes it (the reference
# row) and the search's selections for the rover-local and the team family: egr_team first,
# egr_team_gamma once the search's late team rows were in (2026-12-16), egr_team_botorch once its
# table was complete (2026-12-18), each added before its reporting run
LEARNED = ("egr_sparse", "egr_local_eq4", "egr_team", "egr_team_gamma", "egr_team_botorch")
# the selections with stepping stones within k radii of a POI on every world (the partner-side
# search's rule), added on 2026-12-20 before any reporting run of them
LEARNED += ("egr_local_eq4_near", "egr_team_near")
# the coupling rows with diagnostics (trainer.diagnostics_every): every learned model of the sweep
COUPLING_DIAGNOSED = ("egr_sparse", "egr_local_eq4_near", "egr_team_near", "nn")
# the learned-credit goal, the search's own criteria (paper.credit_search),
# each on the conservative end of its 95 % interval
MIN_SPEARMAN, MIN_COSINE, MIN_SCORE_RATIO = 0.6, 0.5, 0.7
# the couplings the calibrated sweep claims to test (conf/experiment/coupling_sweep.yaml)
COUPLINGS = tuple(float(c) for c in range(2, 10))

HISTORY = (
    "Criteria were written before the paper profile was first run, except: the 5 % magnitude "
    "floor of 'explores the outer ring' (added after the first run showed a significant but 2 % "
    "share) and the coupling-2 row (from the text of sec. 6.3, added after the first look). "
    "The uniform_tight rows (calibration, the paper's claims, and the mechanism rows on both "
    "uniform worlds) were written before any run on reporting seeds 0-9; the calibration "
    "criteria before any EGR run on that world, the mechanism rows after diagnostics of two "
    "tuning seeds (1000, 1001). After these rows were written, uniform_tight's "
    "reward.stones_near_pois (1.3) was chosen on tuning seeds 1000-1002, because EGR with "
    "stepping stones anywhere never observed a POI there; no criterion changed. A ratio whose "
    "D++ mean is 0 is undefined (nan) and counts against the claim. On 2026-12-15, "
    "after round 2's world met D++ >= 1.5x D on its tuning seeds' mean (1.57) and failed on the "
    "reporting seeds (1.23 [0.98, 1.48]), the calibration ratio rows judge the lower end of the "
    "interval, not the mean; written before the calibration runs of the next world."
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

    def generic_text(self) -> str:
        """``text`` with its methods named before any run picks them (EGR for either GP)."""
        names = {}
        for role in ("a", "b"):
            m = getattr(self.statistic, role, None)
            if m is None and isinstance(self.statistic, Both):
                m = getattr(self.statistic.first, role, None)
            names[role] = "EGR" if isinstance(m, tuple) else METHOD_LABELS.get(m, str(m))
        return self.text.format(**names)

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


def _calibration_claims(sweep: str) -> list[Claim]:
    """Does the world pose the paper's problem (paper.calibration)?"""
    return [
        Claim(
            sweep,
            f"{sweep} calibration: the untrained policies observe at most "
            f"{MAX_UNTRAINED_POIS:g} POIs per episode",
            IterationZero(M.POIS_OBSERVED),
            AtMost(MAX_UNTRAINED_POIS),
        ),
        *(
            Claim(
                sweep,
                f"{sweep} calibration: {{a}} ends at least {MIN_RATIO_LOWER_END:g}x {{b}} "
                "(the lower end of the ratio's 95 % interval)",
                ScoreRatio("dpp", other),
                AtLeast(MIN_RATIO_LOWER_END, key="lo", labels=CHECK),
            )
            for other in ("d", "g")
        ),
    ]


def _mechanism_claims(sweep: str, where: str) -> list[Claim]:
    """Are EGR's model counterfactuals informative (trainer.diagnostics), over all of training?"""
    out = []
    for egr in EGR:
        out += [
            Claim(
                sweep,
                f"{where} mechanism: {{a}}'s G_hat(z_-i) is closer to G(z_-i) than the trivial "
                "estimate G(z)",
                ColumnMean(egr, M.DIAG_GMINUS_RMSE, minus=M.DIAG_GMINUS_RMSE_TRIVIAL),
                Beyond(0.0, below=True),
            ),
            Claim(
                sweep,
                f"{where} mechanism: {{a}}'s shaped reward ranks the functional form's stepping "
                "stones above the other rover-steps",
                ColumnMean(egr, M.DIAG_STONE_AUC),
                Beyond(0.5),
            ),
            Claim(
                sweep,
                f"{where} mechanism: {{a}}'s policy gradient points along D++'s",
                ColumnMean(egr, M.DIAG_GRAD_COSINE),
                Beyond(0.0),
            ),
            Claim(
                sweep,
                f"{where} mechanism: {{a}}'s policy gradient is closer to D++'s than {{b}}'s",
                FinalScores(
                    egr,
                    "g",
                    "cosine to D++'s gradient, mean over training, per seed [95 % CI], Welch p",
                    column=M.DIAG_GRAD_COSINE,
                    overall=True,
                ),
                Beats(labels=CHECK),
            ),
        ]
    return out


def _credit_claims(sweep: str, where: str) -> list[Claim]:
    """Does a learned model give D++'s credit without the functional form (the learned-credit goal)?
    Written on 2026-12-15 before any reporting run of egr_local_eq4 or egr_team; egr_team_gamma
    added under the same bars on 2026-12-16 before its reporting run, egr_team_botorch on
    2026-12-18 before its. The uniform world's rows
    (the same bars) were added on 2026-12-18 before any team-GP run on that world, after the
    uniform rows of egr_sparse and egr_local_eq4 had been reported (paper/results/uniform);
    the concentric world's the same day, likewise; the reversed rings' on 2026-12-18 (later that
    day) before any team-GP run there, after their egr_sparse and egr_local_eq4 rows had
    been reported."""
    out = []
    for m in LEARNED:
        out += [
            Claim(
                sweep,
                f"{where} credit: {{a}}'s G_hat(z_-i) is closer to G(z_-i) than the trivial G(z)",
                ColumnMean(m, M.DIAG_GMINUS_RMSE, minus=M.DIAG_GMINUS_RMSE_TRIVIAL),
                Beyond(0.0, below=True),
            ),
            Claim(
                sweep,
                f"{where} credit: {{a}}'s reward ranks rover-steps as D++'s does (Spearman >= "
                f"{MIN_SPEARMAN:g})",
                ColumnMean(m, M.DIAG_REWARD_SPEARMAN),
                Beyond(MIN_SPEARMAN),
            ),
            Claim(
                sweep,
                f"{where} credit: {{a}}'s policy gradient is D++'s (cosine >= {MIN_COSINE:g})",
                ColumnMean(m, M.DIAG_GRAD_COSINE),
                Beyond(MIN_COSINE),
            ),
            Claim(
                sweep,
                f"{where} credit: {{a}} ends at least {MIN_SCORE_RATIO:g}x D++ (the lower end "
                "of the ratio's 95 % interval)",
                ScoreRatio(m, "dpp"),
                AtLeast(MIN_SCORE_RATIO, key="lo", labels=CHECK),
            ),
        ]
    return out


def _coupling_diagnostic_claims(sweep: str, methods: tuple[str, ...]) -> list[Claim]:
    """The learned-credit goal's three diagnostic bars at every coupling (the coupling rows'
    diagnostics, trainer.diagnostics_every), each on the conservative end of its interval:
    written on 2026-12-20 before any coupling-sweep run with diagnostics."""
    bars = (  # (what the claim says, the column and the one it is less, the bar)
        (
            "{a}'s G_hat(z_-i) is closer to G(z_-i) than the trivial G(z) at every coupling "
            "(the upper end of the difference's 95 % interval)",
            (M.DIAG_GMINUS_RMSE, M.DIAG_GMINUS_RMSE_TRIVIAL),
            {"at_most": 0.0, "key": "hi"},
        ),
        (
            "{a}'s reward ranks rover-steps as D++'s does at every coupling (Spearman's lower "
            f"end >= {MIN_SPEARMAN:g})",
            (M.DIAG_REWARD_SPEARMAN, None),
            {"at_least": MIN_SPEARMAN, "key": "lo"},
        ),
        (
            "{a}'s policy gradient is D++'s at every coupling (the cosine's lower end >= "
            f"{MIN_COSINE:g})",
            (M.DIAG_GRAD_COSINE, None),
            {"at_least": MIN_COSINE, "key": "lo"},
        ),
    )
    return [
        Claim(
            sweep,
            f"coupling sweep credit: {text}",
            ColumnPerFacet(m, column, minus=minus, overall=True),
            EveryFacet(**bar, labels=CHECK, expected=COUPLINGS),
        )
        for m in methods
        for text, (column, minus), bar in bars
    ]


def _coupling_credit_claims(sweep: str) -> list[Claim]:
    """The learned-credit score bar at every coupling of a sweep, a row per learned model."""
    return [
        Claim(
            sweep,
            f"coupling sweep credit: {{a}} ends at least {MIN_SCORE_RATIO:g}x D++ at every "
            "coupling (the lower end of the ratio's 95 % interval)",
            RatioPerFacet(m, "dpp"),
            EveryFacet(at_least=MIN_SCORE_RATIO, key="lo", labels=CHECK, expected=COUPLINGS),
        )
        for m in LEARNED
    ]


PAPER_CLAIMS: list[Claim] = [
    *_uniform_claims("uniform", "uniform, coupling 3"),
    *_calibration_claims("uniform_tight"),
    *_uniform_claims("uniform_tight", "uniform_tight, coupling 3"),
    *_mechanism_claims("uniform", "uniform"),
    *_mechanism_claims("uniform_tight", "uniform_tight"),
    *_credit_claims("uniform_tight", "uniform_tight"),
    *_credit_claims("uniform", "uniform"),
    *_credit_claims("concentric", "concentric"),
    *_credit_claims("concentric_reversed", "concentric reversed"),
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
    # the coupling calibration's criteria (paper.calibration) on the reported seeds;
    # written on 2026-12-15 while the reporting runs of the calibrated sweep were running, before
    # any of their numbers was read
    Claim(
        "coupling_sweep",
        f"coupling sweep calibration: D++ observes at least {MIN_FINAL_POIS:g} POI per episode "
        "at every coupling (the lower end of the 95 % interval)",
        ColumnPerFacet("dpp", M.POIS_OBSERVED),
        EveryFacet(at_least=MIN_FINAL_POIS, key="lo", labels=CHECK, expected=COUPLINGS),
    ),
    Claim(
        "coupling_sweep",
        f"coupling sweep calibration: {{a}} ends at least {MIN_RATIO_LOWER_END:g}x {{b}} from "
        f"coupling {MARGIN_FROM_COUPLING} (the lower end of the ratio's 95 % interval)",
        RatioPerFacet("dpp", "d", keep_infinite=True),
        EveryFacet(
            at_least=MIN_RATIO_LOWER_END,
            beyond=MARGIN_FROM_COUPLING - 1,
            key="lo",
            labels=CHECK,
            expected=COUPLINGS,
        ),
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
    # the learned-credit score bar at every coupling, for the learned selections the sweep runs (the
    # rover-local one since 2026-12-18, the team one since 2026-12-20): written on 2026-12-18
    # before any coupling-sweep run of egr_local_eq4 (egr_sparse's coupling rows had been
    # reported, the first host's); the team's rows are judged by the same bar, written before
    # its first coupling-sweep run (2026-12-20)
    *_coupling_credit_claims("coupling_sweep"),
    *_coupling_diagnostic_claims("coupling_sweep", COUPLING_DIAGNOSED),
]

CLAIM_FIELDS = ["sweep", "claim", "statistic", "value", "verdict", "criterion"]


def judge_claims(
    by_sweep: dict[str, Grouped], claims: Sequence[Claim] = PAPER_CLAIMS
) -> list[dict[str, str]]:
    """Every claim whose sweep is present, judged: rows of :data:`CLAIM_FIELDS`."""
    return [row for c in claims if c.sweep in by_sweep for row in c.judge(by_sweep[c.sweep])]
