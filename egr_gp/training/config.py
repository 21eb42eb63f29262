"""The configuration schema of ``egr-train`` (Hydra structured configs) and its range checks.

Importing this module registers every schema in Hydra's ConfigStore (:func:`register_schemas`,
run again before every compose so that kinds registered later are there too), so the configs
compose (``egr-train``, :mod:`egr_gp.training.api`, tests, notebooks using ``hydra.compose``):
``schema`` (:class:`Config`, the whole run), and each registered model, layout and method as
``model/<kind>``, ``env/layout/<kind>`` and ``method/<name>`` (:mod:`egr_gp.training.schemas`).

Each setting has one default, in its dataclass; YAML files set only what differs. OmegaConf
rejects wrong types and unknown keys while composing; :func:`validate_config` rejects
out-of-range values before any training, with one line naming the field: numbers beyond the
float32 range where the environment and the policies compute in float32, a layout file that is
unreadable or holds too many POIs, a ``reward.stones_near_pois`` no sensor can reach, and sizes
whose allocations (:func:`memory_estimates`) cannot fit in the device's memory.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import secrets
from dataclasses import dataclass, field
from typing import Any

import torch
from omegaconf import OmegaConf

from egr_gp.domain.env import RoverEnvConfig, validate_env_config
from egr_gp.domain.layouts import poi_extent
from egr_gp.models import NeuralConfig, SparseGPConfig, TeamGPConfig
from egr_gp.models.gp import machine_cores
from egr_gp.shaping import REWARD_RULES, ShapingConfig, validate_shaping_config
from egr_gp.shaping.features import FeatureConfig, validate_feature_config
from egr_gp.shaping.rules import check_reward_model
from egr_gp.training.schemas import sync_schemas

log = logging.getLogger(__name__)

# `${egr_ceil_div:18,${env.layout.coupling}}`: experiment/coupling_sweep scales the POI count.
if not OmegaConf.has_resolver("egr_ceil_div"):
    OmegaConf.register_new_resolver("egr_ceil_div", lambda a, b: -(-int(a) // int(b)))


def _by_coupling(coupling, table):
    """``${egr_by_coupling:${env.layout.coupling},{2: a, 3: b, ...}}``: the coupling sweep's
    per-coupling world (experiment/coupling_sweep); a coupling without an entry is an error."""
    c = int(coupling)
    if c not in table:
        raise ValueError(
            f"env.layout.coupling={c}: experiment=coupling_sweep has a world for couplings "
            f"{sorted(table)} only"
        )
    return table[c]


if not OmegaConf.has_resolver("egr_by_coupling"):
    OmegaConf.register_new_resolver("egr_by_coupling", _by_coupling)
# `${egr_unique:}` in the default run directory: the process id and a random suffix (cached, so
# one run resolves one name), so that runs started in the same microsecond never share it
if not OmegaConf.has_resolver("egr_unique"):
    OmegaConf.register_new_resolver(
        "egr_unique", lambda: f"{os.getpid()}{secrets.token_hex(2)}", use_cache=True
    )

# trainer.diagnostics_plus: which z_{+n} estimates the diagnostics score beside needed queries
DIAGNOSTICS_PLUS = ("every", "queried")
# the initial log std of the Gaussian policies: beyond these, sampling under- or overflows
INIT_LOG_STD_RANGE = (-20.0, 5.0)

# trainer.seed seeds generators with seed, seed + 1 and seed + 2; all three stay int64 (torch
# refuses seeds of 2^64 and beyond with an overflow error)
MAX_SEED = 2**63 - 3
# the sections computed in float32 (the environment, the policies, the feature maps)
FLOAT32_SECTIONS = ("env", "trainer", "reward.features")
FLOAT32_MAX = float(torch.finfo(torch.float32).max)
GIB = 2**30


@dataclass
class RewardConfig(ShapingConfig):
    """Which reward each rover learns from, and the Algorithm-1 settings.

    Attributes:
        kind: a key of :data:`egr_gp.shaping.REWARD_RULES`: ``g`` (system reward), ``d``
            (difference), ``dpp`` (D++ with the functional form), ``nn`` (the neural baseline
            through Algorithm 1), ``egr`` (a GP per rover: ``method=egr_sparse``, ...),
            ``egr_team`` (one additive team GP, fitted centrally: ``method=egr_team_botorch``).
            Under Hydra the method sets it (``conf/method/*.yaml``).
        timing: ``instantaneous`` (``G(z_t)`` and its counterfactuals at every step) or
            ``increment`` (the running episode objective's increase; functional-form kinds only).
        features: the learned models' input (:class:`~egr_gp.shaping.features.FeatureConfig`).
        neural: the neural baseline's network (``kind=nn``; its seed is the run's).
        anchored: ``egr_team`` only: ``G(z) - (G_hat(z) - G_hat(z_{-i}))`` (the team's eq. 4;
            ``estimated_g`` is the per-rover models'); false: the model's own values.
        plus_queries: which ``z_{+n}`` a learned source estimates: ``stones`` (default), ``all``,
            ``needed`` (no diagnostics; :func:`~egr_gp.shaping.rules.check_reward_model`).
        alpha, std_transform, std_range, threshold, max_partners, std_units: inherited from
            :class:`~egr_gp.shaping.ShapingConfig`.
    """

    kind: str = "egr"
    timing: str = "instantaneous"
    features: FeatureConfig = field(default_factory=FeatureConfig)
    neural: NeuralConfig = field(default_factory=NeuralConfig)
    anchored: bool = True
    plus_queries: str = "stones"

    def shaping(self) -> ShapingConfig:
        """The Algorithm-1 part alone."""
        return ShapingConfig(
            **{f.name: getattr(self, f.name) for f in dataclasses.fields(ShapingConfig)}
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
        seed_batch: S, the seed axis: train seeds ``seed .. seed + S - 1`` in this process as
            one batch of ``S x batch_size`` worlds and ``S x N`` policies (each seed its own
            layout, generators, policies, optimiser state and reward model), each into its own
            run directory ``<run dir>/seed<k>`` with the files a separate run writes. 1: one
            seed, the run directory itself. A bookkeeping setting: it never changes a seed's
            results (tests/training/test_seed_axis.py).
        threads: ``torch.set_num_threads`` (null: torch's default; joblib workers get one).
        keep_heap: fix glibc's mmap and trim thresholds for the process
            (:mod:`egr_gp.training.heap`), so that the iteration's large temporary tensors are
            reused from the heap instead of page-faulted in afresh each time: 0.64-0.87 of an
            iteration's time in a process alone here, 0.87-0.91 with two side by side; the same
            results to the bit. The process keeps its peak heap until it exits. Process-wide
            and not undone; nothing outside glibc. false: the C library's own adaptive
            thresholds.
        progress: show a tqdm progress bar.
        figures: draw ``trajectory.png`` and ``learning_curve.png`` beside each run's
            ``eval_trajectory.pt`` (false: the data files alone, and a resumed run's earlier
            figures removed; a finished run is left as it is). They cost about half a second a
            run, most of a tiny run's time, and ``egr-report`` draws its own figures from the
            data.
        posterior_maps: for GP rewards (egr), save each rover's posterior mean and std over a
            grid of the world, alone with 0 .. coupling-1 imagined partners, at these fractions
            of training (0: after the first update) into ``posterior_maps.pt``; [] for none.
        map_resolution: grid points per axis of those maps.
        device: where the worlds, policies and reward models live: ``cpu`` (default), ``cuda``,
            ``cuda:1``, ...; a device this machine lacks stops the run before training.
        diagnostics: compare the run's counterfactual estimates, shaped rewards and policy
            gradient with the functional form's on the same rollouts (the ``diag_*`` metrics,
            :mod:`egr_gp.training.diagnostics`), at every ``diagnostics_every``-th iteration.
        diagnostics_every: the diagnostics at iterations 0, k, 2k, ... (blank ``diag_*`` cells
            between them). With ``reward.plus_queries=needed`` (only what Algorithm 1 reads) and
            ``diagnostics_plus=every`` k must be > 1: at those iterations the model is asked
            every ``z_{+n}`` for the diagnostics besides the needed ones for training, so the
            training is the same as without the diagnostics and the cost is one full query
            every k iterations.
        diagnostics_plus: which ``z_{+n}`` estimates ``diag_gplus_rmse`` scores beside
            ``reward.plus_queries=needed``: ``every`` (asked again at the diagnostics'
            iterations) or ``queried`` (those Algorithm 1 read, ``Counterfactuals.plus_at``: no
            query more, so the diagnostics may run at every iteration; the RMSE then weighs
            ``n = K`` and the first improving ``n``, and is not comparable with ``every``'s).
            The other diagnostics read ``z_{-i}`` and the rewards, the same either way.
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
    seed_batch: int = 1
    threads: int | None = None
    keep_heap: bool = True
    progress: bool = True
    figures: bool = True
    posterior_maps: list[float] = field(default_factory=lambda: [0.0, 0.1, 0.5, 1.0])
    map_resolution: int = 31
    device: str = "cpu"
    diagnostics: bool = False
    diagnostics_every: int = 1
    diagnostics_plus: str = "every"

    def diagnostics_at(self, iteration: int) -> bool:
        """Whether the diagnostics run at (0-based) ``iteration``."""
        return self.diagnostics and iteration % self.diagnostics_every == 0

    @property
    def diagnostics_ask_every_iteration(self) -> bool:
        """Whether the diagnostics ask every ``z_{+n}`` at every iteration (which
        ``reward.plus_queries=needed`` cannot give); a ValueError naming
        ``trainer.diagnostics_plus`` where it is none of :data:`DIAGNOSTICS_PLUS` (read by the
        config checks and by a Trainer built without them)."""
        if self.diagnostics_plus not in DIAGNOSTICS_PLUS:
            raise ValueError(
                f"trainer.diagnostics_plus must be one of {'|'.join(DIAGNOSTICS_PLUS)}, got "
                f"{self.diagnostics_plus!r}"
            )
        every = self.diagnostics_plus == "every"
        return self.diagnostics and self.diagnostics_every == 1 and every

    def map_iterations(self) -> list[int]:
        """The 1-based iterations after which posterior maps are saved."""
        return sorted({max(1, round(f * self.iterations)) for f in self.posterior_maps})


@dataclass
class Config:
    """The whole run.

    Attributes:
        env: the rover domain (:class:`~egr_gp.domain.env.RoverEnvConfig`).
        reward: which reward and its settings (:class:`RewardConfig`).
        model: the learned GP of the reward kinds that read one (``egr``: a per-rover model
            such as :class:`~egr_gp.models.SparseGPConfig` or
            :class:`~egr_gp.models.ExactGPConfig`; ``egr_team``:
            :class:`~egr_gp.models.TeamGPConfig`), None for the others (``g``, ``d``, ``dpp``,
            and ``nn``, whose network is ``reward.neural``); under Hydra the method sets it
            (``override /model: <kind>``; the seed is the run's ``trainer.seed``).
        trainer: REINFORCE and the run's outputs (:class:`TrainerConfig`).
        resume: false, true (continue the checkpoint in this run's directory, e.g. with
            ``hydra.run.dir=<old run>``), ``auto`` (continue if that checkpoint exists, else
            start; what ``paper.reproduce`` passes), or the path of a run directory to continue.
    """

    env: RoverEnvConfig = field(default_factory=RoverEnvConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    model: Any = None
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    resume: Any = False


def unknown_fields(obj: Any, prefix: str = "") -> list[str]:
    """Keys a config holds beyond its dataclass fields (``+trainer.foo=1`` gets through Hydra's
    composition and ``OmegaConf.to_object`` as an extra attribute), dotted, recursively."""
    if not dataclasses.is_dataclass(obj):
        return []
    names = {f.name for f in dataclasses.fields(obj)}
    out = [f"{prefix}{k}" for k in vars(obj) if k not in names and not k.startswith("_")]
    for name in names:
        out += unknown_fields(getattr(obj, name), f"{prefix}{name}.")
    return out


def non_finite_fields(obj: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """``(dotted field, value)`` of every float (or list of floats) that is NaN or infinite."""
    return _fields_where(obj, prefix, lambda x: isinstance(x, float) and not math.isfinite(x))


def beyond_float32_fields(obj: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """``(dotted field, value)`` of every number (or list of numbers) whose magnitude is beyond
    the float32 range (``|x| > 3.4e38``: it would be inf in the environment's tensors)."""
    return _fields_where(
        obj,
        prefix,
        lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and abs(x) > FLOAT32_MAX,
    )


def _fields_where(obj: Any, prefix: str, bad: Any) -> list[tuple[str, Any]]:
    """``(dotted field, value)`` of every leaf ``x`` (or list holding one) with ``bad(x)``."""
    if dataclasses.is_dataclass(obj):
        dot = f"{prefix}." if prefix else ""
        out = []
        for f in dataclasses.fields(obj):
            out += _fields_where(getattr(obj, f.name), f"{dot}{f.name}", bad)
        return out
    if isinstance(obj, (list, tuple)):
        return [(prefix, list(obj))] if any(bad(x) for x in obj) else []
    return [(prefix, obj)] if bad(obj) else []


def validate_config(cfg: Config) -> None:
    """Raise a ValueError naming the first out-of-range field: unknown keys, non-finite
    numbers, then each section's ranges."""
    extra = unknown_fields(cfg)
    if extra:
        raise ValueError(
            f"unknown config key(s) {', '.join(extra)}: the schema has no such field "
            "(egr-train --cfg job shows every key)"
        )
    for name, value in non_finite_fields(cfg):
        raise ValueError(f"{name} must be finite, got {value!r}")
    for section in FLOAT32_SECTIONS:
        for name, value in beyond_float32_fields(_section(cfg, section), section):
            raise ValueError(
                f"{name} must be within the float32 range (|x| <= {FLOAT32_MAX:.4g}) that the "
                f"environment and the policies compute in, got {value!r}"
            )
    validate_env_config(cfg.env)
    world = (cfg.env.world_width, cfg.env.world_height)
    # reads and checks a file layout now, before anything of the run is written
    n_pois, total_value = poi_extent(cfg.env.layout, n_rovers=cfg.env.n_rovers, world=world)
    r = cfg.reward
    if r.kind not in REWARD_RULES:
        raise ValueError(f"reward.kind must be one of {tuple(REWARD_RULES)}, got {r.kind!r}")
    rule = REWARD_RULES[r.kind]
    if r.timing not in rule.timings:
        raise ValueError(
            f"reward.timing must be one of {rule.timings} for reward.kind={r.kind}, got "
            f"{r.timing!r} (learned models model the instantaneous G(z), so increments are for "
            f"the kinds of the functional form)"
        )
    validate_shaping_config(r.shaping())
    check_stones_reachable(r.stones_near_pois, cfg.env, total_value)
    check_optimism(cfg, total_value)
    try:
        validate_feature_config(r.features)
    except ValueError as e:  # the features module names features.<field>
        raise ValueError(f"reward.{e}") from None
    t = cfg.trainer
    check_reward_model(r, cfg.model, diagnostics=t.diagnostics_ask_every_iteration)
    for name in ("iterations", "batch_size", "hidden", "layers", "checkpoint_every", "seed_batch"):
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
    lo, hi = INIT_LOG_STD_RANGE
    if not lo <= t.init_log_std <= hi:
        raise ValueError(
            f"trainer.init_log_std must be in [{lo:g}, {hi:g}] (a std of e^{hi:g} already covers "
            f"the action range [-1, 1] many times over), got {t.init_log_std!r}"
        )
    if not 0 <= t.gamma <= 1:
        raise ValueError(f"trainer.gamma must be in [0, 1], got {t.gamma!r}")
    if not t.entropy_coef >= 0:
        raise ValueError(f"trainer.entropy_coef must be >= 0, got {t.entropy_coef!r}")
    if t.threads is not None and t.threads < 1:
        raise ValueError(f"trainer.threads must be >= 1 or null, got {t.threads!r}")
    every = t.diagnostics_every
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"trainer.diagnostics_every must be an integer >= 1, got {every!r}")
    if not 0 <= t.seed <= MAX_SEED:
        raise ValueError(
            f"trainer.seed must be an integer in [0, 2^63 - 3] (its generators are seeded with "
            f"seed, seed + 1 and seed + 2, each an int64), got {t.seed!r}"
        )
    if t.seed + t.seed_batch - 1 > MAX_SEED:
        raise ValueError(
            f"trainer.seed + trainer.seed_batch - 1 must be <= 2^63 - 3 (the last seed of the "
            f"batch), got {t.seed} + {t.seed_batch} - 1"
        )
    check_memory(cfg, validate_device(t.device), n_pois)
    if not (isinstance(cfg.resume, bool) or isinstance(cfg.resume, str)):
        raise ValueError(f"resume must be true, false or a run directory, got {cfg.resume!r}")


def max_poi_sensor(env: RoverEnvConfig, total_value: float) -> float:
    """The largest POI-quadrant sensor value a rover can read: every POI (values summing to at
    most ``total_value``) in one quadrant at the clamp distance ``env.min_dist``, so
    ``V / min_dist`` (``sensor_density=inverse``) or ``V / min_dist^2`` (``inverse_sq``)."""
    return total_value / env.min_dist ** (1 if env.sensor_density == "inverse" else 2)


def max_optimism(cfg: Config, total_value: float) -> float:
    """The largest ``reward.alpha`` whose optimism keeps REINFORCE's float32 sums finite.

    The optimistic value adds at most ``alpha * u * std_range[1]`` to a reward (the clip and
    the normalised std both end at ``hi``), ``u`` the std unit: 1 with
    ``reward.std_units=absolute``, else the model's reward scale (``model.reward_scale``, or
    the RMS of the rewards held, at most the largest POI value sum ``total_value``, or 1).
    Summed over a seed's ``trainer.batch_size x env.episode_length x env.n_rovers`` rewards (the
    returns sum a rover's steps, the logged ``shaped_reward_mean`` all of them), with a factor 4
    for the mean reward, the baseline and the normalisation, that must stay below float32's
    3.4e38 (``reward.alpha=1e37`` with the paper's [0.4, 1.2] gave inf returns, NaN advantages
    and, after them, NaN actions; ``1e308`` an inf optimism)."""
    r, t = cfg.reward, cfg.trainer
    hi = float(r.std_range[1])
    unit = 1.0
    if r.std_units == "reward_scale":
        scale = getattr(cfg.model, "reward_scale", None)
        unit = float(scale) if scale is not None else max(float(total_value), 1.0)
    count = t.batch_size * cfg.env.episode_length * cfg.env.n_rovers
    per_unit = 4.0 * count * hi * unit
    return FLOAT32_MAX / per_unit if per_unit > 0 else math.inf


def check_optimism(cfg: Config, total_value: float) -> None:
    """Refuse a ``reward.alpha`` beyond :func:`max_optimism` for the rules with a GP (whose
    std the optimism scales), naming it, the fields it depends on and the allowed range."""
    if REWARD_RULES[cfg.reward.kind].model not in ("gp", "team"):
        return
    bound, r, t = max_optimism(cfg, total_value), cfg.reward, cfg.trainer
    if r.alpha > bound:
        raise ValueError(
            f"reward.alpha must be in [0, {bound:.4g}], got {r.alpha!r}: alpha x "
            f"reward.std_range[1]={r.std_range[1]:g} x the std unit (reward.std_units="
            f"{r.std_units}) over the trainer.batch_size={t.batch_size} x env.episode_length="
            f"{cfg.env.episode_length} x env.n_rovers={cfg.env.n_rovers} rewards of a batch "
            f"would overflow the float32 sums REINFORCE computes (|x| <= {FLOAT32_MAX:.4g})"
        )


def check_stones_reachable(threshold: float, env: RoverEnvConfig, total_value: float) -> None:
    """A ``reward.stones_near_pois`` above :func:`max_poi_sensor` would turn the stepping stones
    off without a word: refused, naming the largest reachable value."""
    top = max_poi_sensor(env, total_value)
    if threshold > top:
        raise ValueError(
            f"reward.stones_near_pois={threshold!r} is above the largest POI-quadrant sensor "
            f"value a rover can read in this world, {top:.6g} (all POI value, {total_value:g}, "
            f"in one quadrant at env.min_dist={env.min_dist:g}), so no stepping stone would "
            f"ever be added; use a value in [0, {top:.6g}] (0: everywhere)"
        )


def memory_estimates(cfg: Config, n_pois: int) -> list[tuple[str, int, str]]:
    """``(setting, bytes, what)``: lower bounds of the largest allocations of a run, each of
    which must fit at once (so a setting they refuse could not run).

    * rollouts: the environment's trajectory ``[B, T + 1, N, 2]`` and the rollout's copy, the
      observations ``[B, T, N, 8]`` as a list of steps and stacked (float32), and the sensors'
      work tensors ``[B, N, P + N]`` (four float32, one int64);
    * a sparse GP (GP rewards): per rover the statistics ``S [M, M]`` and, while its posterior
      is factorised, ``C_mm``, its Cholesky factor and ``Q`` (float64);
    * a team GP (team rewards): per seed the statistics ``S [M, M]`` and, while one posterior
      is factorised, ``C_UU``, its Cholesky factor and ``Q`` (float64); and the kernel features
      of a batch's steps, ``[B T N, M]`` float64 (``observe``, before summing over the rovers);
    * posterior maps (GP and team rewards, when saved): each rover alone at each of ``R^2``
      points, the positions ``[N, R^2, N, 2]``, the sensors ``[N R^2, N, 8]`` and their work
      tensors ``[N R^2, N, P + N]``.
    """
    t, n, steps = cfg.trainer, cfg.env.n_rovers, cfg.env.episode_length
    targets = n_pois + n
    rollout = (
        t.seed_batch * t.batch_size * n * (2 * 8 * (steps + 1) + 2 * 32 * steps + 24 * targets)
    )
    worlds = f"trainer.batch_size={t.batch_size}" + (
        f" x trainer.seed_batch={t.seed_batch}" if t.seed_batch > 1 else ""
    )
    out = [(worlds, rollout, "its rollouts")]
    if REWARD_RULES[cfg.reward.kind].model not in ("gp", "team"):  # the GP reward models
        return out
    if isinstance(cfg.model, SparseGPConfig):
        m = cfg.model.n_inducing
        out.append((f"model.n_inducing={m}", 4 * 8 * n * m * m, "its sparse GPs' statistics"))
    if isinstance(cfg.model, TeamGPConfig):
        m = cfg.model.n_inducing
        out.append(
            (f"model.n_inducing={m}", 8 * (t.seed_batch + 3) * m * m, "its team GPs' statistics")
        )
        features = 8 * t.batch_size * steps * n * m
        out.append(
            (
                f"model.n_inducing={m} with trainer.batch_size={t.batch_size}",
                features,
                "its team GP's features of a batch",
            )
        )
    if t.posterior_maps:
        r = t.map_resolution
        maps = n * n * r * r * (8 + 32 + 24 * targets)
        out.append((f"trainer.map_resolution={r}", maps, "its posterior maps"))
    return out


def usable_threads(threads: int, field_name: str) -> int:
    """``threads``, or the machine's cores (:func:`~egr_gp.models.gp.machine_cores`) with a
    warning naming ``field_name`` where it asks for more: more threads than cores only spin
    against each other (``trainer.threads=1000`` took 14 s for 3 tiny iterations). A cap, not a
    refusal, so that settings written for a larger machine (the paper's scripts pass
    ``trainer.threads=2``) still run on a smaller one."""
    cores = machine_cores()
    if threads <= cores:
        return threads
    log.warning(
        "%s=%d is more than this machine's %d core(s) (allowed: 1 to %d, or null); using %d",
        field_name,
        threads,
        cores,
        cores,
        cores,
    )
    return cores


def device_memory(device: torch.device) -> tuple[int, str] | None:
    """``(bytes, whose)``: the memory of ``device`` (a GPU's own, else the machine's physical
    memory), or None where it cannot be read."""
    if device.type == "cuda":
        return torch.cuda.get_device_properties(device).total_memory, f"{device}'s"
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"), "this machine's"
    except (AttributeError, ValueError, OSError):
        return None


def check_memory(cfg: Config, device: torch.device, n_pois: int) -> None:
    """Refuse a setting whose allocations (:func:`memory_estimates`) exceed the device's
    memory, naming it and both sizes, before anything is allocated."""
    have = device_memory(device)
    if have is None:
        return
    limit, whose = have
    for setting, need, what in memory_estimates(cfg, n_pois):
        if need > limit:
            raise ValueError(
                f"{setting} needs about {need / GIB:,.1f} GiB for {what}, more than {whose} "
                f"{limit / GIB:,.1f} GiB of memory; lower it"
            )


def validate_device(spec: str, field_name: str = "trainer.device") -> torch.device:
    """The torch device ``spec`` names, or a ValueError saying why this machine cannot use it."""
    try:
        device = torch.device(spec)
    except (RuntimeError, TypeError) as e:
        raise ValueError(
            f"{field_name} must name a torch device such as cpu, cuda or cuda:0, got {spec!r} "
            f"({str(e).splitlines()[0]})"
        ) from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"{field_name}={spec}: this machine has no CUDA device "
                "(torch.cuda.is_available() is False); use trainer.device=cpu"
            )
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(
                f"{field_name}={spec}: this machine has {torch.cuda.device_count()} CUDA "
                f"device(s), so the index must be below that"
            )
    elif device.type == "mps":
        if not torch.backends.mps.is_available():
            raise ValueError(f"{field_name}={spec}: MPS is not available on this machine")
    elif device.type != "cpu":
        raise ValueError(f"{field_name} must be cpu, cuda[:index] or mps, got {spec!r}")
    return device


def _section(cfg: Any, dotted: str) -> Any:
    for name in dotted.split("."):
        cfg = getattr(cfg, name)
    return cfg


def register_schemas() -> None:
    """Store :class:`Config` and every registered model, layout and method in Hydra's
    ConfigStore (:func:`~egr_gp.training.schemas.sync_schemas`); call it before composing."""
    sync_schemas(Config)


register_schemas()
