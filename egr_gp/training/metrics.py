"""The names of the per-iteration metrics: one place for the trainer that writes them and the
report that reads them (``metrics.csv`` columns, TensorBoard tags ``charts/<name>``).

Columns, in the order a row has them: ``iteration``; the batch's episode objective (mean, std);
the mean shaped reward and mean ``G(z_t)``; the policy loss and std; POIs observed per episode;
where POI values differ, the objective earned from the POIs of each value; the shaping stats
(Algorithm 1's mean n, the mean posterior std at ``z_{+n}``); the reward model's stats
(``model_*``; the team model's are :data:`TEAM_MODEL_COLUMNS`); with ``trainer.diagnostics``,
the ``diag_*`` columns; the wall time.
"""

from __future__ import annotations

from collections.abc import Iterable

ITERATION = "iteration"
OBJECTIVE = "objective_mean"
OBJECTIVE_STD = "objective_std"
SHAPED_REWARD = "shaped_reward_mean"
G_MEAN = "g_mean"
LOSS = "loss"
POLICY_STD = "policy_std"
POIS_OBSERVED = "pois_observed"
PARTNERS = "partners_mean"
# the mean posterior std at the z_{+n} estimated (Counterfactuals.plus_at): every one by
# default; with the team GP's stones only where stepping stones are on; with plus_queries=needed
# (per-rover or team) mostly n = 1 and n = K at the rover-steps whose stones are on, so not
# comparable across those settings
POSTERIOR_STD = "posterior_std_mean"
MODEL_PREFIX = "model_"
# the team model's stats (reward.kind=egr_team, TeamGPRewardModel.stats; one model per seed, so
# its own values): steps seen and held in its reservoir, inducing inputs, the mean lengthscale,
# the outputscale and noise variance (unit reward scale), the reward scale
TEAM_MODEL_COLUMNS = tuple(
    MODEL_PREFIX + name
    for name in (
        "n_seen",
        "n_held",
        "n_inducing",
        "lengthscale",
        "outputscale",
        "noise",
        "reward_scale",
    )
)
WALL_TIME = "wall_time"

# counterfactual-fidelity diagnostics (trainer.diagnostics; egr_gp.training.diagnostics)
DIAG_GMINUS_RMSE = "diag_gminus_rmse"
DIAG_GMINUS_RMSE_TRIVIAL = "diag_gminus_rmse_trivial"
# over every z_{+n}, or beside plus_queries=needed with trainer.diagnostics_plus=queried over the
# queried ones (Counterfactuals.plus_at): not comparable across the two
DIAG_GPLUS_RMSE = "diag_gplus_rmse"
DIAG_STONE_AUC = "diag_stone_auc"
DIAG_PARTNERS_AGREE = "diag_partners_agree"
DIAG_REWARD_SPEARMAN = "diag_reward_spearman"
DIAG_GRAD_COSINE = "diag_grad_cosine"
DIAG_COLUMNS = (
    DIAG_GMINUS_RMSE,
    DIAG_GMINUS_RMSE_TRIVIAL,
    DIAG_GPLUS_RMSE,
    DIAG_STONE_AUC,
    DIAG_PARTNERS_AGREE,
    DIAG_REWARD_SPEARMAN,
    DIAG_GRAD_COSINE,
)

# the objective earned from the POIs worth v: objective_value5, objective_value15 on the rings
_VALUE_PREFIX = "objective_value"


def objective_value_column(value: float) -> str:
    """The column of the objective earned from the POIs worth ``value``."""
    return f"{_VALUE_PREFIX}{value:g}"


def value_columns(columns: Iterable[str]) -> dict[str, str]:
    """``{column: value}`` for the per-POI-value objective columns among ``columns``, in order
    of the value (values as written, e.g. ``"15"``)."""
    found = {c: c.removeprefix(_VALUE_PREFIX) for c in columns if c.startswith(_VALUE_PREFIX)}
    return dict(sorted(found.items(), key=lambda kv: float(kv[1])))
