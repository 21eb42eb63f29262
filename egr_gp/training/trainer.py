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
at the end ``eval_trajectory.pt`` with ``trajectory.png`` and ``learning_curve.png``; for GP
rewards ``posterior_maps.pt`` at ``trainer.posterior_maps``.

Shapes: B worlds, T steps, N = A rovers, P POIs, K partners, D features.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor
from tqdm import tqdm

from egr_gp.domain.env import RoverEnv
from egr_gp.models import GP_MODELS, NeuralRewardModel, RewardModel
from egr_gp.shaping import REWARD_RULES, ModelCounterfactuals, Rollout, TrueCounterfactuals
from egr_gp.shaping.features import feature_dim
from egr_gp.training import checkpoint
from egr_gp.training import metrics as M
from egr_gp.training.config import Config, validate_device
from egr_gp.training.diagnostics import counterfactual_diagnostics, per_rover_cosine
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
    config = dataclasses.replace(cfg.reward.neural, seed=seed)
    return NeuralRewardModel(n, dim, config, device=device)


def _gp_model(cfg: Config, n: int, dim: int, seed: int, device) -> RewardModel:
    model_class = GP_MODELS[cfg.model.kind].model
    return model_class(n, dim, dataclasses.replace(cfg.model, seed=seed), device=device)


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

    def __init__(self, cfg: Config, out_dir: str | Path) -> None:
        self.cfg = cfg
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        t = cfg.trainer
        if t.threads is not None:
            torch.set_num_threads(t.threads)
        torch.manual_seed(t.seed)
        self.device = validate_device(t.device)
        self.env = RoverEnv(cfg.env, batch_size=t.batch_size, device=self.device)
        self.env.reset(seed=t.seed)
        self.n = cfg.env.n_rovers
        self.k = cfg.reward.max_partners or max(self.n - 1, 1)
        self.world = (cfg.env.world_width, cfg.env.world_height)
        gen = torch.Generator(device="cpu").manual_seed(t.seed + 1)
        self.policy = PolicyEnsemble(
            self.n,
            hidden=t.hidden,
            layers=t.layers,
            init_log_std=t.init_log_std,
            generator=gen,
            device=self.device,
        )
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=t.lr)
        self.sampler = torch.Generator(device=self.device).manual_seed(t.seed + 2)
        self.rule = REWARD_RULES[cfg.reward.kind]
        self.source = self._make_source()
        self.model = self.source.model
        self._map_at = set(t.map_iterations()) if self.rule.uses_gp else set()
        # the diagnostics' functional form (same timing as the rule, so that dpp is a self-check)
        self._diag_source = TrueCounterfactuals.for_env(
            cfg.env, max_partners=self.k, timing=cfg.reward.timing
        )
        self._diag_reuses_cf = self.rule.source == "true" and self.rule.minus and self.rule.plus
        self._cuda = self.device.type == "cuda"
        self.iteration_index = 0
        self.rows: list[dict[str, float]] = []
        self.elapsed = 0.0

    def _make_source(self) -> TrueCounterfactuals | ModelCounterfactuals:
        return _SOURCES[self.rule.source](self)

    def _true_source(self) -> TrueCounterfactuals:
        timing = self.cfg.reward.timing
        return TrueCounterfactuals.for_env(self.cfg.env, max_partners=self.k, timing=timing)

    def _model_source(self) -> ModelCounterfactuals:
        r, seed = self.cfg.reward, self.cfg.trainer.seed
        dim = feature_dim(r.features.kind)
        model = _MODELS[self.rule.model](self.cfg, self.n, dim, seed, self.device)
        return ModelCounterfactuals(
            model,
            r.shaping(),
            r.features,
            max_partners=self.k,
            world=self.world,
            min_dist=self.cfg.env.min_dist,
        )

    # -- the loop -------------------------------------------------------------------------------

    def run(self) -> list[dict[str, float]]:
        """Train from the current iteration to ``trainer.iterations``; returns the metric rows."""
        t = self.cfg.trainer
        metrics = MetricsLog(self.out, self.iteration_index)
        log.info(
            "run %s: reward=%s%s, %d rovers, B=%d, iterations %d..%d, seed %d, device %s",
            self.out,
            self.cfg.reward.kind,
            f" ({self.cfg.model.kind} GP)" if self.rule.uses_gp else "",
            self.n,
            t.batch_size,
            self.iteration_index,
            t.iterations,
            t.seed,
            self.device,
        )
        bar = tqdm(
            range(self.iteration_index, t.iterations),
            initial=self.iteration_index,
            total=t.iterations,
            disable=not t.progress,
            desc=f"{self.cfg.reward.kind}",
        )
        try:
            for it in bar:
                start = time.perf_counter()
                fits = self.model.n_fits if self.model is not None else 0
                row = self.iteration()
                self.elapsed += time.perf_counter() - start
                row = {M.ITERATION: it, **row, M.WALL_TIME: round(self.elapsed, 4)}
                self.rows.append(row)
                self.iteration_index = it + 1
                metrics.append(row)
                if self.model is not None and self.model.n_fits > fits:
                    stats = {k: v for k, v in row.items() if k.startswith(M.MODEL_PREFIX)}
                    log.info("iteration %d: reward model refit: %s", it + 1, _fmt(stats))
                if self.iteration_index in self._map_at:
                    self.save_posterior_maps()
                bar.set_postfix(objective=f"{row[M.OBJECTIVE]:.3f}")
                done = self.iteration_index == t.iterations
                if self.iteration_index % t.checkpoint_every == 0 or done:
                    self.save_checkpoint()
            metrics.add_hparams(checkpoint.plain(dataclasses.asdict(self.cfg)), self.rows)
        finally:
            metrics.close()
        path = self.evaluate()
        last = self.rows[-1] if self.rows else {}
        log.info(
            "run %s done: %d iterations in %.1f s, last objective %.4f, evaluation in %s",
            self.out,
            len(self.rows),
            self.elapsed,
            last.get(M.OBJECTIVE, float("nan")),
            path,
        )
        return self.rows

    def iteration(self) -> dict[str, float]:
        """One iteration: roll out, observe, counterfactuals, rule, policy-gradient step."""
        batch = self.rollout()
        model_stats = self.source.observe(batch.rollout)
        cf = self.source(batch.rollout, minus=self.rule.minus, plus=self.rule.plus)
        shaped = self.rule.shape(cf, self.n, self.cfg.reward.threshold)
        diag, reference = {}, None
        if self.cfg.trainer.diagnostics:  # the functional form's view of the same rollouts
            true = cf if self._diag_reuses_cf else self._diag_source(batch.rollout)
            reference = REWARD_RULES["dpp"].shape(true, self.n, 0.0)
            diag = counterfactual_diagnostics(cf, shaped, true, reference)
        loss, cosine = self.policy_gradient(
            batch, shaped.reward, None if reference is None else reference.reward
        )
        if reference is not None:
            diag[M.DIAG_GRAD_COSINE] = cosine
        objective = batch.objective
        return {
            M.OBJECTIVE: float(objective.mean()),
            M.OBJECTIVE_STD: float(objective.std()) if objective.numel() > 1 else 0.0,
            M.SHAPED_REWARD: float(shaped.reward.mean()),
            M.G_MEAN: float(batch.rollout.g.mean()),
            M.LOSS: float(loss),
            M.POLICY_STD: float(self.policy.log_std.detach().exp().mean()),
            **self._poi_stats(batch.poi_best),
            **shaped.stats,
            **model_stats,
            **diag,
        }

    def _poi_stats(self, poi_best: Tensor) -> dict[str, float]:
        """POIs observed per episode and, where POI values differ (the concentric rings), the
        objective earned from the POIs of each value."""
        stats = {M.POIS_OBSERVED: float((poi_best > 0).sum(-1).float().mean())}
        values = self.env.values
        distinct = torch.unique(values)
        if distinct.numel() > 1:
            for v in distinct.tolist():
                share = (poi_best * (values == v)).sum(-1).mean()
                stats[M.objective_value_column(v)] = float(share)
        return stats

    def rollout(self) -> Batch:
        """B episodes of T steps with actions sampled from the policies."""
        obs = self.env.reset()
        obs_after, g, log_probs = [], [], []
        for _ in range(self.cfg.env.episode_length):
            actions, log_prob, entropy = self.policy.sample(obs, self.sampler)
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
        """Discounted per-rover returns of ``rewards [B, T, N]`` minus the per-step, per-rover
        mean over the batch, optionally normalised."""
        t = self.cfg.trainer
        returns = torch.zeros_like(rewards)
        running = torch.zeros_like(rewards[:, 0])
        for step in range(rewards.shape[1] - 1, -1, -1):  # a loop over time, not over rovers
            running = rewards[:, step] + t.gamma * running
            returns[:, step] = running
        advantages = returns - returns.mean(0, keepdim=True)
        if t.normalize_advantages:
            advantages = advantages / (advantages.std() + 1e-8)
        return advantages

    def policy_gradient(
        self, batch: Batch, shaped: Tensor, reference: Tensor | None = None
    ) -> tuple[Tensor, float]:
        """REINFORCE step on ``shaped`` ``[B, T, N]``. Returns the loss and, given
        ``reference`` rewards (the functional form's D++), the mean per-rover cosine between the
        two policy gradients (nan otherwise)."""
        pg_loss = -(batch.log_prob * self.advantages(shaped)).mean()
        loss = pg_loss - self.cfg.trainer.entropy_coef * batch.entropy.mean()
        cosine = float("nan")
        self.optimizer.zero_grad()
        loss.backward(retain_graph=reference is not None)
        if reference is not None:
            # The update's own backward pass gives the shaped gradient: only the entropy term
            # (a function of log_std alone, a tiny graph) is added back, so the diagnostics cost
            # one extra pass through the policies (the reference's), not two.
            params = list(self.policy.parameters())
            coef = self.cfg.trainer.entropy_coef
            g_entropy = torch.autograd.grad(batch.entropy.mean(), params, allow_unused=True)
            g_pg = [
                (p.grad if p.grad is not None else torch.zeros_like(p))
                + (coef * e if e is not None else 0.0)
                for p, e in zip(params, g_entropy, strict=True)
            ]
            ref_loss = -(batch.log_prob * self.advantages(reference)).mean()
            g_ref = torch.autograd.grad(ref_loss, params, allow_unused=True)
            g_ref = [
                torch.zeros_like(p) if g is None else g for p, g in zip(params, g_ref, strict=True)
            ]
            cosine = per_rover_cosine(g_pg, g_ref)
        self.optimizer.step()
        return loss.detach(), cosine

    # -- outputs -------------------------------------------------------------------------------

    @torch.no_grad()
    def evaluate(self) -> Path:
        """One episode with the policies' mean actions; saves its trajectory and the plots."""
        env = RoverEnv(self.cfg.env, batch_size=1, device=self.device)
        obs = env.reset(seed=self.cfg.trainer.seed)
        for _ in range(self.cfg.env.episode_length):
            out = env.step(self.policy(obs))
            obs = out.obs
        return save_evaluation(
            self.out,
            env,
            float(out.objective[0]),
            self.rows,
            world=self.world,
            label=self.cfg.reward.kind,
        )

    def save_posterior_maps(self) -> Path:
        """Append this iteration's posterior maps to ``posterior_maps.pt``."""
        from egr_gp.training.analysis import posterior_maps

        n_max = min(int(self.env.coupling.max()) - 1, self.k)
        maps = posterior_maps(
            self.model,
            self.env,
            self.cfg.reward.features,
            self.k,
            n_max,
            self.cfg.trainer.map_resolution,
        )
        return append_posterior_maps(self.out, self.iteration_index, maps, self.env)

    # -- checkpoints ----------------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        return {
            "iteration": self.iteration_index,
            "elapsed": self.elapsed,
            "config": checkpoint.frozen_config(self.cfg),
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "model": None if self.model is None else self.model.state_dict(),
            "rng": {
                "sampler": self.sampler.get_state(),
                "env": self.env.generator.get_state(),
                "torch": torch.get_rng_state(),
                **({"cuda": torch.cuda.get_rng_state(self.device)} if self._cuda else {}),
            },
            "rows": self.rows,
        }

    def save_checkpoint(self) -> Path:
        """Write ``checkpoints/last.pt`` atomically."""
        path = checkpoint.save(self.out / "checkpoints" / "last.pt", self.state())
        log.info("iteration %d: checkpoint %s", self.iteration_index, path)
        return path

    def load_checkpoint(self, path: str | Path) -> None:
        """Continue from a checkpoint; raises :class:`CheckpointError` with a clear message."""
        # on the host: RNG states must stay there; modules and models copy to their device
        state = checkpoint.load(path, self.cfg, map_location="cpu")
        checkpoint.check_progress(
            state, Path(path), self.cfg.trainer.iterations, self.out / "metrics.csv"
        )
        try:
            self.policy.load_state_dict(state["policy"])
            self.optimizer.load_state_dict(state["optimizer"])
            if self.model is not None:
                self.model.load_state_dict(state["model"])
            self.sampler.set_state(state["rng"]["sampler"])
            self.env.generator.set_state(state["rng"]["env"])
            torch.set_rng_state(state["rng"]["torch"])
            if self._cuda:
                torch.cuda.set_rng_state(state["rng"]["cuda"], self.device)
            self.iteration_index, self.elapsed = int(state["iteration"]), float(state["elapsed"])
            self.rows = list(state["rows"])
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as e:
            first = (str(e).strip().splitlines() or [""])[0][:200]
            raise CheckpointError(
                f"{path} does not fit this run ({type(e).__name__}: {first})"
            ) from None
        rewrite_metrics(self.out, self.rows)  # drop rows a killed run wrote after its checkpoint
        log.info("resumed %s at iteration %d", path, self.iteration_index)


_SOURCES = {"true": Trainer._true_source, "model": Trainer._model_source}


def _fmt(stats: dict[str, float]) -> str:
    return ", ".join(f"{k.removeprefix(M.MODEL_PREFIX)}={v:.4g}" for k, v in stats.items())
