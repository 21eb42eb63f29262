"""REINFORCE for independent rover policies, with any reward of :data:`egr_gp.shaping.REWARD_RULES`.

One iteration, read top to bottom in :meth:`Trainer.iteration`:

1. **Roll out** B episodes of T steps in B parallel copies of the world (one batched env).
2. **Observe**: the counterfactual source takes the rollouts in; for a learned model this is
   Algorithm 1's "update the posterior" with every step's features and the broadcast ``G(z_t)``,
   once per batch (the model refits on its own schedule, ``model.fit_every``).
3. **Counterfactuals**: the source returns ``G``, ``G(z_{-i})``, ``G(z_{+n})`` and the std per step
   (:mod:`egr_gp.shaping.counterfactuals`: the functional form or the model's estimates).
4. **Rule**: the reward kind's rule turns them into per-step, per-rover rewards (G broadcast, D,
   or Algorithm 1; :mod:`egr_gp.shaping.rules`).
5. **Policy gradient**: discounted per-rover returns, minus the per-step per-rover mean return over
   the batch (baseline), optionally normalised; entropy bonus; Adam.

Outputs (:mod:`egr_gp.training.outputs`, :mod:`egr_gp.training.checkpoint`): ``metrics.csv``,
TensorBoard events (``tb/``), ``checkpoints/last.pt`` every ``checkpoint_every`` iterations, and
at the end ``eval_trajectory.pt`` with ``trajectory.png`` and ``learning_curve.png`` (unless
``trainer.figures=false``); for GP
rewards ``posterior_maps.pt`` at ``trainer.posterior_maps``.

The seed axis (``trainer.seed_batch = S``): the S seeds ``seed .. seed + S - 1`` train as one
batch, a batch dimension and not a second trainer: ``S x B`` worlds (seed-major groups of B, each
group its seed's layout and generator), ``S x N`` stacked policies with one Adam, one sampling
generator per seed, and per seed its own reward model (a learned source is one per seed,
:class:`~egr_gp.shaping.counterfactuals.GroupedCounterfactuals`), advantages, loss, metrics
row, checkpoint, evaluation and run directory (``<run dir>/seed<k>``). Every per-seed quantity is
computed on the seed's own slice of the batch with the same operations as a run of that seed
alone, so each seed gets its separate run's results (tests/training/test_seed_axis.py).

Shapes: B worlds (S seed groups of b), T steps, N = A rovers, P POIs, K partners, D features.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import torch
from torch import Tensor
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from egr_gp.domain.env import RoverEnv
from egr_gp.models import REWARD_MODELS, TEAM_MODELS, NeuralRewardModel, RewardModel
from egr_gp.shaping import REWARD_RULES, ModelCounterfactuals, Rollout, TrueCounterfactuals
from egr_gp.shaping.counterfactuals import GroupedCounterfactuals
from egr_gp.shaping.features import feature_dim
from egr_gp.shaping.rules import Shaped, check_reward_model, shaped_stats
from egr_gp.shaping.team_counterfactuals import TeamCounterfactuals
from egr_gp.training import checkpoint, reinforce
from egr_gp.training import metrics as M
from egr_gp.training.config import Config, usable_threads, validate_device
from egr_gp.training.diagnostics import counterfactual_diagnostics, per_rover_cosine
from egr_gp.training.heap import keep_heap
from egr_gp.training.outputs import (
    MetricsLog,
    append_posterior_maps,
    rewrite_metrics,
    save_evaluation,
)
from egr_gp.training.policies import PolicyEnsemble

CheckpointError = checkpoint.CheckpointError
log = logging.getLogger(__name__)  # Hydra's job log (<run dir>/<job>.log) receives these


def _neural_model(cfg: Config, n: int, dim: int, seed: int, device) -> RewardModel:
    return NeuralRewardModel(n, dim, cfg.reward.neural, seed=seed, device=device)


def _gp_model(cfg: Config, n: int, dim: int, seed: int, device) -> RewardModel:
    # the constructor contract of a registered per-rover model (egr_gp.models.base.RewardModel)
    model_class = REWARD_MODELS[cfg.model.kind].model
    return model_class(n, dim, cfg.model, seed=seed, device=device)


# a rule's ``model`` and ``source`` fields name these (egr_gp.shaping.rules)
_MODELS = {"neural": _neural_model, "gp": _gp_model}


@dataclass
class Batch:
    """One iteration's B episodes.

    Attributes:
        rollout: what the counterfactual source reads (positions, obs, G per step).
        objective: ``[B]`` episode objectives; poi_best: ``[B, P]`` each POI's best score.
        log_prob: ``[B, T, N]`` log-probabilities of the sampled actions; entropy: ``[N]``.
    """

    rollout: Rollout
    objective: Tensor
    poi_best: Tensor
    log_prob: Tensor
    entropy: Tensor


class Trainer:
    """Trains N rover policies under the configured reward (see the module docstring).

    Args:
        cfg: the run's :class:`~egr_gp.training.config.Config` (validated).
        out_dir: the run directory.
    """

    def __init__(self, cfg: Config, out_dir: str | Path, seeds: list[int] | None = None) -> None:
        self.cfg = cfg
        t = cfg.trainer
        # the config checks' reward/model pairing, also for a Trainer built without them
        check_reward_model(cfg.reward, cfg.model, diagnostics=t.diagnostics_ask_every_iteration)
        # the seed axis: seed_batch consecutive seeds (or the given ones), each its own directory
        self.seeds = list(seeds) if seeds is not None else [t.seed + k for k in range(t.seed_batch)]
        self.n_seeds = s = len(self.seeds)
        self.out = Path(out_dir)
        batch_dirs = t.seed_batch > 1  # a seed axis writes <run dir>/seed<k>, even for one seed
        self.outs = [self.out / f"seed{k}" for k in self.seeds] if batch_dirs else [self.out]
        for out in self.outs:
            out.mkdir(parents=True, exist_ok=True)
        if t.threads is not None:  # more threads than cores: capped, with a warning
            torch.set_num_threads(usable_threads(t.threads, "trainer.threads"))
        if t.keep_heap and not keep_heap():  # reuse the large temporaries' memory
            log.info("trainer.keep_heap: not glibc, or it refused the thresholds; heap as it is")
        if getattr(cfg.model, "fit_threads", None) is not None:  # capped in fitting_threads
            usable_threads(cfg.model.fit_threads, "model.fit_threads")
        torch.manual_seed(self.seeds[0])
        self.device = validate_device(t.device)
        self.env = RoverEnv(cfg.env, batch_size=t.batch_size * s, device=self.device, groups=s)
        self.env.reset(seed=self.seeds[0] if s == 1 else self.seeds)
        self.n = cfg.env.n_rovers
        self.k = cfg.reward.max_partners or max(self.n - 1, 1)
        self.world = (cfg.env.world_width, cfg.env.world_height)
        gens = [torch.Generator(device="cpu").manual_seed(k + 1) for k in self.seeds]
        self.policy = PolicyEnsemble(
            self.n,
            hidden=t.hidden,
            layers=t.layers,
            init_log_std=t.init_log_std,
            generator=gens[0] if s == 1 else gens,
            device=self.device,
        )
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=t.lr)
        self.samplers = [torch.Generator(device=self.device).manual_seed(k + 2) for k in self.seeds]
        self.sampler = self.samplers[0]
        self.rule = REWARD_RULES[cfg.reward.kind]
        self.source = self._make_source()
        # one reward model per seed (None for the functional form)
        self.models = getattr(self.source, "models", None) or [self.source.model] * self.n_seeds
        self.model = self.models[0]
        maps = self.rule.model in ("gp", "team")  # posterior maps of the GP reward models
        self._map_at = set(t.map_iterations()) if maps else set()
        # the diagnostics' functional form (same timing as the rule, so that dpp is a self-check)
        self._diag_source = TrueCounterfactuals.for_env(
            cfg.env, max_partners=self.k, timing=cfg.reward.timing
        )
        if s > 1:
            self._diag_source = GroupedCounterfactuals([self._diag_source] * s)
        self._diag_reuses_cf = self.rule.source == "true" and self.rule.minus and self.rule.plus
        self._cuda = self.device.type == "cuda"
        self.iteration_index = 0
        self.seed_rows: list[list[dict[str, float]]] = [[] for _ in self.seeds]
        self.elapsed = 0.0

    @property
    def rows(self) -> list[dict[str, float]]:
        """The metric rows of the first seed (the only one without a seed axis)."""
        return self.seed_rows[0]

    def seed_config(self, s: int) -> Config:
        """The config of seed ``s``'s run alone (``trainer.seed`` its seed, no seed axis)."""
        trainer = dataclasses.replace(self.cfg.trainer, seed=self.seeds[s], seed_batch=1)
        return dataclasses.replace(self.cfg, trainer=trainer)

    def _worlds(self, s: int) -> slice:
        b = self.cfg.trainer.batch_size
        return slice(s * b, (s + 1) * b)

    def _agents(self, s: int) -> slice:
        return slice(s * self.n, (s + 1) * self.n)

    def _make_source(self):
        if self.n_seeds == 1:
            return _SOURCES[self.rule.source](self)
        if self.rule.source != "true":  # a learned source: one model per seed
            return GroupedCounterfactuals([_SOURCES[self.rule.source](self, k) for k in self.seeds])
        return GroupedCounterfactuals([_SOURCES[self.rule.source](self)] * self.n_seeds)

    def _true_source(self) -> TrueCounterfactuals:
        timing = self.cfg.reward.timing
        return TrueCounterfactuals.for_env(self.cfg.env, max_partners=self.k, timing=timing)

    def _model_source(self, seed: int | None = None) -> ModelCounterfactuals:
        r = self.cfg.reward
        seed = self.seeds[0] if seed is None else seed
        dim = feature_dim(r.features.kind)
        model = _MODELS[self.rule.model](self.cfg, self.n, dim, seed, self.device)
        return ModelCounterfactuals(
            model,
            r.shaping(),
            r.features,
            max_partners=self.k,
            world=self.world,
            min_dist=self.cfg.env.min_dist,
            plus_queries=r.plus_queries,
        )

    def _team_source(self, seed: int | None = None) -> TeamCounterfactuals:
        """The team GP's source: one model of G (this seed's, one group), fitted centrally."""
        r, seed = self.cfg.reward, self.seeds[0] if seed is None else seed
        config, dim = self.cfg.model, feature_dim(r.features.kind)
        model_class = TEAM_MODELS[config.kind].model
        model = model_class(1, dim, config, seed=seed, seeds=[seed], device=self.device)
        kw = dict(max_partners=self.k, world=self.world, min_dist=self.cfg.env.min_dist, groups=1)
        kw.update(anchored=r.anchored, plus_queries=r.plus_queries)
        return TeamCounterfactuals(model, r.shaping(), r.features, **kw)

    # -- the loop -------------------------------------------------------------------------------

    def run(self) -> list[dict[str, float]]:
        """Train from the current iteration to ``trainer.iterations``; returns the metric rows
        (of the first seed; every seed's are in :attr:`seed_rows`)."""
        t = self.cfg.trainer
        logs = [MetricsLog(out, self.iteration_index) for out in self.outs]
        log.info(
            "run %s: reward=%s%s, %d rovers, B=%d, iterations %d..%d, seed%s %s, device %s",
            self.out,
            self.cfg.reward.kind,
            f" ({self.cfg.model.kind} GP)" if self.rule.uses_gp else "",
            self.n,
            t.batch_size,
            self.iteration_index,
            t.iterations,
            "s" if self.n_seeds > 1 else "",
            ",".join(map(str, self.seeds)),
            self.device,
        )
        bar = tqdm(
            range(self.iteration_index, t.iterations),
            initial=self.iteration_index,
            total=t.iterations,
            disable=not t.progress,
            desc=f"{self.cfg.reward.kind}",
        )
        # the log's console lines print above the bar (tqdm.write), not into it
        with logging_redirect_tqdm():
            try:
                for it in bar:
                    start = time.perf_counter()
                    fits = [m.n_fits if m is not None else 0 for m in self.models]
                    rows = self.iteration()
                    self.elapsed += time.perf_counter() - start
                    for k, (row, metrics) in enumerate(zip(rows, logs, strict=True)):
                        row = {M.ITERATION: it, **row, M.WALL_TIME: round(self.elapsed, 4)}
                        self.seed_rows[k].append(row)
                        metrics.append(row)
                        model = self.models[k]
                        if model is not None and model.n_fits > fits[k]:
                            stats = {c: v for c, v in row.items() if c.startswith(M.MODEL_PREFIX)}
                            log.info("iteration %d: reward model refit: %s", it + 1, _fmt(stats))
                    self.iteration_index = it + 1
                    if self.iteration_index in self._map_at:
                        self.save_posterior_maps()
                    bar.set_postfix(objective=f"{self.seed_rows[0][-1][M.OBJECTIVE]:.3f}")
                    done = self.iteration_index == t.iterations
                    if self.iteration_index % t.checkpoint_every == 0 or done:
                        self.save_checkpoint()
                for k, metrics in enumerate(logs):
                    config = checkpoint.plain(dataclasses.asdict(self.seed_config(k)))
                    metrics.add_hparams(config, self.seed_rows[k])
            finally:
                for metrics in logs:
                    metrics.close()
        paths = self.evaluate()
        for k, out in enumerate(self.outs):
            last = self.seed_rows[k][-1] if self.seed_rows[k] else {}
            log.info(
                "run %s done: %d iterations in %.1f s, last objective %.4f, evaluation in %s",
                out,
                len(self.seed_rows[k]),
                self.elapsed,
                last.get(M.OBJECTIVE, float("nan")),
                paths[k],
            )
        return self.rows

    def iteration(self) -> list[dict[str, float]]:
        """One iteration of every seed: roll out, observe, counterfactuals, rule, policy-gradient
        step. Returns one metrics row per seed."""
        batch = self.rollout()
        model_stats = self.source.observe(batch.rollout)
        if isinstance(model_stats, dict):  # one source for every seed (the functional form)
            model_stats = [model_stats] * self.n_seeds
        cf = self.source(batch.rollout, minus=self.rule.minus, plus=self.rule.plus)
        shaped = self.rule.shape(cf, self.n, self.cfg.reward.threshold)
        true = reference = None
        diag_cf = cf
        if self.cfg.trainer.diagnostics_at(self.iteration_index):
            needed = self.cfg.reward.plus_queries == "needed" and self.rule.source != "true"
            if needed and self.cfg.trainer.diagnostics_plus == "every":
                # every z_{+n} for the diagnostics; the training keeps the needed ones' rewards
                diag_cf = self.source(
                    batch.rollout, minus=self.rule.minus, plus=self.rule.plus, every=True
                )
            # the functional form's view of the same rollouts
            true = cf if self._diag_reuses_cf else self._diag_source(batch.rollout)
            reference = REWARD_RULES["dpp"].shape(true, self.n, 0.0)
        losses, cosines = self.policy_gradient(
            batch, shaped.reward, None if reference is None else reference.reward
        )
        log_std = self.policy.log_std.detach()
        rows = []
        for k in range(self.n_seeds):  # a seed's metrics from its own slice of the batch
            worlds, groups = self._worlds(k), self.n_seeds
            objective = batch.objective[worlds]
            cf_k = cf.group(k, groups)
            shaped_k = shaped if groups == 1 else _group_shaped(shaped, worlds)
            stats = shaped.stats if groups == 1 else shaped_stats(shaped_k, cf_k)
            diag = {}
            if reference is not None:
                diag = counterfactual_diagnostics(
                    diag_cf.group(k, groups),
                    shaped_k,
                    true.group(k, groups),
                    reference if groups == 1 else _group_shaped(reference, worlds),
                )
                diag[M.DIAG_GRAD_COSINE] = cosines[k]
            elif self.cfg.trainer.diagnostics:  # between the diagnostics' iterations: blanks
                diag = dict.fromkeys(M.DIAG_COLUMNS, float("nan"))
            rows.append(
                {
                    M.OBJECTIVE: float(objective.mean()),
                    M.OBJECTIVE_STD: float(objective.std()) if objective.numel() > 1 else 0.0,
                    M.SHAPED_REWARD: float(shaped.reward[worlds].mean()),
                    M.G_MEAN: float(batch.rollout.g[worlds].mean()),
                    M.LOSS: float(losses[k]),
                    M.POLICY_STD: float(log_std[self._agents(k)].exp().mean()),
                    **self._poi_stats(batch.poi_best[worlds], self.env.values[worlds]),
                    **stats,
                    **model_stats[k],
                    **diag,
                }
            )
        return rows

    def _poi_stats(self, poi_best: Tensor, values: Tensor) -> dict[str, float]:
        """POIs observed per episode and, where POI values differ (the concentric rings), the
        objective earned from the POIs of each value."""
        stats = {M.POIS_OBSERVED: float((poi_best > 0).sum(-1).float().mean())}
        distinct = torch.unique(values)
        if distinct.numel() > 1:
            for v in distinct.tolist():
                share = (poi_best * (values == v)).sum(-1).mean()
                stats[M.objective_value_column(v)] = float(share)
        return stats

    def rollout(self) -> Batch:
        """B episodes of T steps (b per seed) with actions sampled from the policies."""
        obs = self.env.reset()
        obs_after, g, log_probs = [], [], []
        samplers = self.sampler if self.n_seeds == 1 else self.samplers
        for _ in range(self.cfg.env.episode_length):
            actions, log_prob, entropy = self.policy.sample(obs, samplers)
            out = self.env.step(actions)
            obs = out.obs
            obs_after.append(obs)
            g.append(out.reward)
            log_probs.append(log_prob)
        rollout = Rollout(
            self.env.trajectory.clone(),
            torch.stack(obs_after, dim=1),
            torch.stack(g, dim=1),
            self.env.layout,
        )
        return Batch(
            rollout,
            out.objective.clone(),
            self.env.best_scores.clone(),
            torch.stack(log_probs, dim=1),
            entropy,
        )

    def advantages(self, rewards: Tensor) -> Tensor:
        """Each seed's advantages of ``rewards [B, T, N]`` (:func:`reinforce.advantages`)."""
        t = self.cfg.trainer
        worlds = [self._worlds(k) for k in range(self.n_seeds)]
        return reinforce.advantages(rewards, t.gamma, worlds, t.normalize_advantages)

    def _losses(self, batch: Batch, advantages: Tensor, entropy_coef: float) -> list[Tensor]:
        """Each seed's REINFORCE loss (:func:`reinforce.seed_losses`)."""
        worlds = [self._worlds(k) for k in range(self.n_seeds)]
        agents = [self._agents(k) for k in range(self.n_seeds)]
        return reinforce.seed_losses(
            batch.log_prob, batch.entropy, advantages, worlds, agents, entropy_coef
        )

    def policy_gradient(
        self, batch: Batch, shaped: Tensor, reference: Tensor | None = None
    ) -> tuple[list[Tensor], list[float]]:
        """REINFORCE step on ``shaped`` ``[B, T, N]``. Returns each seed's loss and, given
        ``reference`` rewards (the functional form's D++), each seed's mean per-rover cosine
        between the two policy gradients (nan otherwise). The seeds' losses are summed: a
        seed's parameters get exactly the gradient of its own loss."""
        coef = self.cfg.trainer.entropy_coef
        losses = self._losses(batch, self.advantages(shaped), coef)
        loss = losses[0] if self.n_seeds == 1 else torch.stack(losses).sum()
        cosines = [float("nan")] * self.n_seeds
        self.optimizer.zero_grad()
        loss.backward(retain_graph=reference is not None)
        if reference is not None:
            # The update's own backward pass gives the shaped gradient: only the entropy term
            # (a function of log_std alone, a tiny graph) is added back, so the diagnostics cost
            # one extra pass through the policies (the reference's), not two.
            params = list(self.policy.parameters())
            entropy = sum(
                batch.entropy[self._agents(k)].mean() if self.n_seeds > 1 else batch.entropy.mean()
                for k in range(self.n_seeds)
            )
            g_entropy = torch.autograd.grad(entropy, params, allow_unused=True)
            g_pg = [
                (p.grad if p.grad is not None else torch.zeros_like(p))
                + (coef * e if e is not None else 0.0)
                for p, e in zip(params, g_entropy, strict=True)
            ]
            ref = self._losses(batch, self.advantages(reference), 0.0)
            ref_loss = ref[0] if self.n_seeds == 1 else torch.stack(ref).sum()
            g_ref = torch.autograd.grad(ref_loss, params, allow_unused=True)
            g_ref = [
                torch.zeros_like(p) if g is None else g for p, g in zip(params, g_ref, strict=True)
            ]
            cosines = [
                per_rover_cosine(
                    [g[self._agents(k)] for g in g_pg], [g[self._agents(k)] for g in g_ref]
                )
                for k in range(self.n_seeds)
            ]
        self.optimizer.step()
        return [x.detach() for x in losses], cosines

    # -- outputs and checkpoints (each seed's, as a run of that seed alone writes them) --------

    @torch.no_grad()
    def evaluate(self) -> list[Path]:
        """One episode per seed with its policies' mean actions; saves its trajectory (and the
        plots, with ``trainer.figures``) into the seed's directory."""
        paths = []
        for k, seed in enumerate(self.seeds):  # once per run: a loop over seeds
            policy = self.policy if self.n_seeds == 1 else self.policy.group(k)
            env = RoverEnv(self.cfg.env, batch_size=1, device=self.device)
            obs = env.reset(seed=seed)
            for _ in range(self.cfg.env.episode_length):
                out = env.step(policy(obs))
                obs = out.obs
            path = save_evaluation(
                self.outs[k],
                env,
                float(out.objective[0]),
                self.seed_rows[k],
                world=self.world,
                label=self.cfg.reward.kind,
                figures=self.cfg.trainer.figures,
            )
            paths.append(path)
        return paths

    def save_posterior_maps(self) -> list[Path]:
        """Append this iteration's posterior maps to each seed's ``posterior_maps.pt``."""
        from egr_gp.training.analysis import posterior_maps

        n_max = min(int(self.env.coupling.max()) - 1, self.k)
        paths = []
        for k, model in enumerate(self.models):
            env = self.env if self.n_seeds == 1 else self._seed_env(k)
            maps = posterior_maps(
                model, env, self.cfg.reward.features, self.k, n_max, self.cfg.trainer.map_resolution
            )
            paths.append(append_posterior_maps(self.outs[k], self.iteration_index, maps, env))
        return paths

    def _seed_env(self, k: int) -> SimpleNamespace:
        """What the posterior maps read of the environment, for seed ``k``'s worlds."""
        worlds, env = self._worlds(k), self.env
        return SimpleNamespace(
            config=env.config,
            pois=env.pois[worlds],
            values=env.values[worlds],
            radius=env.radius[worlds],
            coupling=env.coupling[worlds],
        )

    def state(self, k: int = 0) -> dict[str, Any]:
        """Seed ``k``'s checkpoint: what a run of that seed alone would save."""
        policy, optimizer = self.policy.state_dict(), self.optimizer.state_dict()
        if self.n_seeds > 1:  # every policy parameter and Adam moment is rover-first
            agents = self._agents(k)
            policy = {name: v[agents].clone() for name, v in policy.items()}
            optimizer = {
                "state": {
                    i: {m: v if m == "step" else v[agents].clone() for m, v in st.items()}
                    for i, st in optimizer["state"].items()
                },
                "param_groups": optimizer["param_groups"],
            }
        model = self.models[k]
        return {
            "iteration": self.iteration_index,
            "elapsed": self.elapsed,
            "config": checkpoint.frozen_config(self.seed_config(k)),
            "policy": policy,
            "optimizer": optimizer,
            "model": None if model is None else model.state_dict(),
            "rng": {
                "sampler": self.samplers[k].get_state(),
                "env": self.env.generators[k].get_state(),
                "torch": torch.get_rng_state(),
                **({"cuda": torch.cuda.get_rng_state(self.device)} if self._cuda else {}),
            },
            "rows": self.seed_rows[k],
        }

    def save_checkpoint(self) -> list[Path]:
        """Write each seed's ``checkpoints/last.pt`` atomically."""
        paths = []
        for k, out in enumerate(self.outs):
            path = checkpoint.save(out / "checkpoints" / "last.pt", self.state(k))
            log.info("iteration %d: checkpoint %s", self.iteration_index, path)
            paths.append(path)
        return paths

    def load_checkpoint(self, path: str | Path | list[str | Path]) -> None:
        """Continue from a checkpoint (one per seed, all at one iteration); raises
        :class:`CheckpointError` with a clear message."""
        paths = [Path(p) for p in path] if isinstance(path, (list, tuple)) else [Path(path)]
        if len(paths) != self.n_seeds:
            raise CheckpointError(f"{self.n_seeds} checkpoints expected, got {len(paths)}")
        states = []
        for k, p in enumerate(paths):
            # on the host: RNG states must stay there; modules and models copy to their device
            state = checkpoint.load(p, self.seed_config(k), map_location="cpu")
            iterations, metrics = self.cfg.trainer.iterations, self.outs[k] / "metrics.csv"
            checkpoint.check_progress(state, p, iterations, metrics)
            states.append(state)
        at = {int(st["iteration"]) for st in states}
        if len(at) > 1:
            raise CheckpointError(
                f"the seeds' checkpoints are at different iterations ({sorted(at)}): "
                "resume them separately"
            )
        try:
            if self.n_seeds == 1:
                self.policy.load_state_dict(states[0]["policy"])
                self.optimizer.load_state_dict(states[0]["optimizer"])
            else:
                self.policy.load_state_dict(
                    {n: torch.cat([st["policy"][n] for st in states]) for n in states[0]["policy"]}
                )
                self.optimizer.load_state_dict(
                    checkpoint.stack_optimizer_states([st["optimizer"] for st in states])
                )
            for k, st in enumerate(states):
                if self.models[k] is not None:
                    self.models[k].load_state_dict(st["model"])
                self.samplers[k].set_state(st["rng"]["sampler"])
                self.env.generators[k].set_state(st["rng"]["env"])
            torch.set_rng_state(states[0]["rng"]["torch"])
            if self._cuda:
                torch.cuda.set_rng_state(states[0]["rng"]["cuda"], self.device)
            self.iteration_index = int(states[0]["iteration"])
            self.elapsed = float(states[0]["elapsed"])
            self.seed_rows = [list(st["rows"]) for st in states]
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as e:
            first = (str(e).strip().splitlines() or [""])[0][:200]
            raise CheckpointError(
                f"{paths[0]} does not fit this run ({type(e).__name__}: {first})"
            ) from None
        for out, rows in zip(self.outs, self.seed_rows, strict=True):
            rewrite_metrics(out, rows)  # drop rows a killed run wrote after its checkpoint
        log.info("resumed %s at iteration %d", ", ".join(map(str, paths)), self.iteration_index)


def _group_shaped(shaped: Shaped, worlds: slice) -> Shaped:
    """A rule's output for one seed's worlds (its stats are recomputed by the caller)."""
    partners = None if shaped.partners is None else shaped.partners[worlds]
    return Shaped(shaped.reward[worlds], partners, {})


_SOURCES = dict(true=Trainer._true_source, model=Trainer._model_source, team=Trainer._team_source)


def _fmt(stats: dict[str, float]) -> str:
    return ", ".join(f"{k.removeprefix(M.MODEL_PREFIX)}={v:.4g}" for k, v in stats.items())
