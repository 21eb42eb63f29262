"""The configuration schema of ``egr-train`` (Hydra structured configs) and its range checks.

``Config`` is registered in Hydra's ConfigStore as ``schema``; ``conf/config.yaml`` composes it
with the groups ``env/`` (uniform, concentric, file), ``reward/`` (g, d, dpp, nn, egr), ``model/``
(exact, sparse) and ``trainer/``. OmegaConf rejects wrong types and unknown keys while composing;
:func:`validate_config` rejects out-of-range values before any training, with one line naming the
field. Every field has a real default, so a bare ``egr-train`` runs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from egr_gp.env import RoverEnvConfig, validate_env_config
from egr_gp.features import FEATURE_MAPS, FeatureConfig
from egr_gp.models.exact import POLICIES, ExactGPConfig, GPHyperConfig, validate_exact_config
from egr_gp.models.gp import KERNELS
from egr_gp.models.neural import NeuralConfig
from egr_gp.models.sparse import SparseGPConfig
from egr_gp.shaping import ShapingConfig, validate_shaping_config

# `${egr_ceil_div:18,${env.layout.coupling}}`: experiment/coupling_sweep scales the POI count.
if not OmegaConf.has_resolver("egr_ceil_div"):
    OmegaConf.register_new_resolver("egr_ceil_div", lambda a, b: -(-int(a) // int(b)))

REWARD_KINDS = ("g", "d", "dpp", "nn", "egr")
TIMINGS = ("instantaneous", "increment")
MODEL_KINDS = ("exact", "sparse")


@dataclass
class RewardConfig(ShapingConfig):
    """Which reward each rover learns from, and the Algorithm-1 settings.

    Attributes:
        kind: ``g`` (system reward), ``d`` (difference), ``dpp`` (D++ with the functional form, the
            oracle), ``nn`` (the neural baseline through Algorithm 1), ``egr`` (a GP model).
        timing: ``instantaneous`` (reward ``G(z_t)`` and its counterfactuals at every step) or
            ``increment`` (the increase of the running episode objective, which sums to the episode
            objective; for g, d and dpp, whose counterfactuals are exact; learned models model the
            instantaneous G).
        features: the learned models' input (:class:`~egr_gp.features.FeatureConfig`).
        neural: the neural baseline's settings (``kind=nn``).
        alpha, std_transform, std_range, threshold, max_partners, std_units: inherited from
            :class:`~egr_gp.shaping.ShapingConfig`.
    """

    kind: str = "egr"
    timing: str = "instantaneous"
    features: FeatureConfig = field(default_factory=FeatureConfig)
    neural: NeuralConfig = field(default_factory=NeuralConfig)

    def shaping(self) -> ShapingConfig:
        """The Algorithm-1 part alone."""
        return ShapingConfig(
            **{f.name: getattr(self, f.name) for f in dataclasses.fields(ShapingConfig)}
        )


@dataclass
class ModelConfig(GPHyperConfig):
    """The GP reward model of ``reward=egr`` (``kind`` exact or sparse) and its update schedule.

    Attributes:
        kind: ``exact`` (bounded memory, cached Cholesky) or ``sparse`` (inducing points).
        capacity, policy: the exact model's memory (:class:`~egr_gp.models.ExactGPConfig`).
        n_inducing, fit_capacity: the sparse model's (:class:`~egr_gp.models.SparseGPConfig`).
        fit_every: refit hyperparameters after this many training iterations (0: never).
        fit_growth: each interval between refits is this times the previous one (1: every
            ``fit_every`` iterations; 2: after 5, 15, 35, 75, ... for ``fit_every=5``), so that
            hyperparameters follow the data early and refits stop dominating long runs.
        fit_points, fit_steps: lighter than the models' defaults (256 points, 30 Adam steps).
        the rest: kernel, likelihood and fitting settings (:class:`GPHyperConfig`).
    """

    kind: str = "sparse"
    # training-time refits are lighter than the models' own defaults (500 points, 50 steps: ~8 s
    # for 10 agents here) so that a refit every 10 iterations costs ~0.08 s per iteration
    fit_points: int = 256
    fit_steps: int = 30
    capacity: int = 1000
    policy: str = "window"
    n_inducing: int = 64  # suits D <= 4 (the default position_count features); 128-256 for sensors
    fit_capacity: int = 1000
    fit_every: int = 10
    fit_growth: float = 1.0
    query_chunk: int | None = None  # null: the model's default (exact 256, sparse 1024)

    def refit_iterations(self, iterations: int) -> set[int]:
        """The 1-based training iterations after which hyperparameters are refit."""
        out: set[int] = set()
        if not self.fit_every:
            return out
        step, at = float(self.fit_every), float(self.fit_every)
        while round(at) <= iterations:
            out.add(round(at))
            step *= self.fit_growth
            at += step
        return out

    def hyper(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(GPHyperConfig)}

    def _chunk(self) -> dict[str, int]:
        return {} if self.query_chunk is None else {"query_chunk": self.query_chunk}

    def exact(self) -> ExactGPConfig:
        return ExactGPConfig(
            **self.hyper(), capacity=self.capacity, policy=self.policy, **self._chunk()
        )

    def sparse(self) -> SparseGPConfig:
        return SparseGPConfig(
            **self.hyper(),
            n_inducing=self.n_inducing,
            fit_capacity=self.fit_capacity,
            **self._chunk(),
        )


@dataclass
class TrainerConfig:
    """REINFORCE with one independent policy per rover.

    Attributes:
        iterations: training iterations; each runs ``batch_size`` episodes in parallel worlds.
        batch_size: B, parallel episodes per iteration.
        lr: Adam learning rate of the policies.
        gamma: discount of the per-rover returns.
        entropy_coef: weight of the Gaussian policies' entropy bonus.
        hidden, layers: each policy's MLP (8 sensors -> hidden x layers -> (dx, dy)).
        init_log_std: initial log std of the Gaussian policies.
        normalize_advantages: divide advantages by their std (after subtracting the baseline, the
            per-step, per-rover mean return over the batch).
        checkpoint_every: save a checkpoint every this many iterations (and at the end).
        seed: seeds the world, the policies, the sampling and the models.
        threads: ``torch.set_num_threads`` (null: torch's default; joblib workers get one).
        progress: show a tqdm progress bar.
        posterior_maps: for GP rewards (egr), save each rover's posterior mean and std over a
            grid of the world, alone with 0 .. coupling-1 imagined partners, at these fractions
            of training (0: after the first update) into ``posterior_maps.pt``; [] for none.
        map_resolution: grid points per axis of those maps.
    """

    iterations: int = 200
    batch_size: int = 32
    lr: float = 3e-3
    gamma: float = 0.99
    entropy_coef: float = 1e-3
    hidden: int = 32
    layers: int = 2
    init_log_std: float = -0.5
    normalize_advantages: bool = True
    checkpoint_every: int = 10
    seed: int = 0
    threads: int | None = None
    progress: bool = True
    posterior_maps: list[float] = field(default_factory=lambda: [0.0, 0.1, 0.5, 1.0])
    map_resolution: int = 31

    def map_iterations(self) -> list[int]:
        """The 1-based iterations after which posterior maps are saved."""
        return sorted({max(1, round(f * self.iterations)) for f in self.posterior_maps})


@dataclass
class Config:
    """The whole run. ``resume``: false, true (continue the checkpoint in this run's directory,
    e.g. with ``hydra.run.dir=<old run>``), ``auto`` (continue if that checkpoint exists, else
    start; what ``egr-reproduce`` passes), or the path of a run directory to continue."""

    env: RoverEnvConfig = field(default_factory=RoverEnvConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    resume: Any = False


def validate_config(cfg: Config) -> None:
    """Raise a ValueError naming the first out-of-range field."""
    validate_env_config(cfg.env)
    r = cfg.reward
    if r.kind not in REWARD_KINDS:
        raise ValueError(f"reward.kind must be one of {REWARD_KINDS}, got {r.kind!r}")
    if r.timing not in TIMINGS:
        raise ValueError(f"reward.timing must be one of {TIMINGS}, got {r.timing!r}")
    if r.timing == "increment" and r.kind in ("nn", "egr"):
        raise ValueError(
            "reward.timing=increment is for g, d and dpp: learned models (nn, egr) model the "
            "instantaneous G(z), so use reward.timing=instantaneous"
        )
    validate_shaping_config(r.shaping())
    if r.features.kind not in FEATURE_MAPS:
        raise ValueError(
            f"reward.features.kind must be one of {FEATURE_MAPS}, got {r.features.kind!r}"
        )
    if not r.features.count_radius > 0:
        raise ValueError(
            f"reward.features.count_radius must be > 0, got {r.features.count_radius!r}"
        )
    m = cfg.model
    if m.kind not in MODEL_KINDS:
        raise ValueError(f"model.kind must be one of {MODEL_KINDS}, got {m.kind!r}")
    if m.kernel not in KERNELS:
        raise ValueError(f"model.kernel must be one of {KERNELS}, got {m.kernel!r}")
    if m.policy not in POLICIES:
        raise ValueError(f"model.policy must be one of {POLICIES}, got {m.policy!r}")
    validate_exact_config(m.exact())
    for name in ("n_inducing", "fit_capacity"):
        if getattr(m, name) < 1:
            raise ValueError(f"model.{name} must be >= 1, got {getattr(m, name)!r}")
    if m.fit_every < 0:
        raise ValueError(f"model.fit_every must be >= 0, got {m.fit_every!r}")
    if not m.fit_growth >= 1:
        raise ValueError(f"model.fit_growth must be >= 1, got {m.fit_growth!r}")
    t = cfg.trainer
    for name in ("iterations", "batch_size", "hidden", "layers", "checkpoint_every"):
        if getattr(t, name) < 1:
            raise ValueError(f"trainer.{name} must be >= 1, got {getattr(t, name)!r}")
    if any(not 0 <= f <= 1 for f in t.posterior_maps):
        raise ValueError(
            f"trainer.posterior_maps must be fractions in [0, 1], got {list(t.posterior_maps)}"
        )
    if t.map_resolution < 2:
        raise ValueError(f"trainer.map_resolution must be >= 2, got {t.map_resolution!r}")
    if not t.lr > 0:
        raise ValueError(f"trainer.lr must be > 0, got {t.lr!r}")
    if not 0 <= t.gamma <= 1:
        raise ValueError(f"trainer.gamma must be in [0, 1], got {t.gamma!r}")
    if not t.entropy_coef >= 0:
        raise ValueError(f"trainer.entropy_coef must be >= 0, got {t.entropy_coef!r}")
    if t.threads is not None and t.threads < 1:
        raise ValueError(f"trainer.threads must be >= 1 or null, got {t.threads!r}")
    if not (isinstance(cfg.resume, bool) or isinstance(cfg.resume, str)):
        raise ValueError(f"resume must be true, false or a run directory, got {cfg.resume!r}")


# `schema` in conf/config.yaml's defaults: importing this module is enough to compose the configs
# (egr-train, tests, notebooks using hydra.compose).
ConfigStore.instance().store(name="schema", node=Config)
