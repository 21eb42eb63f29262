"""REINFORCE for independent rover policies, with any reward: G, D, D++ (oracle), NN or EGR.

One iteration, read top to bottom in :meth:`Trainer.iteration`:

1. **Roll out** B episodes of T steps in B parallel copies of the world (one batched env).
2. **Update the reward model** (nn, egr) with every step's features and the broadcast ``G(z_t)``:
   once per batch of rollouts, the batched form of Algorithm 1's "update the posterior first";
   hyperparameters refit after ``model.fit_every`` iterations, then at intervals growing by
   ``model.fit_growth``.
3. **Shape**: each rover's per-step reward from Algorithm 1 (the oracle's true counterfactuals, the
   model's estimates), or G / D directly.
4. **Policy gradient**: discounted per-rover returns, minus the per-step per-rover mean return over
   the batch (baseline), optionally normalised; entropy bonus; Adam.

Outputs in the run directory: ``metrics.csv``, TensorBoard events (``tb/``), the resolved config
(``config.yaml``), ``checkpoints/last.pt`` every ``checkpoint_every`` iterations (policies,
optimiser, reward model, RNG states, metrics so far; written atomically), and at the end
``eval_trajectory.pt`` with ``trajectory.png`` and ``learning_curve.png``; for GP rewards,
``posterior_maps.pt`` (:func:`egr_gp.analysis.posterior_maps` at ``trainer.posterior_maps``).

Shapes: B worlds, T steps, N = A rovers, P POIs, K partners, D features.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import time
from pathlib import Path
from typing import Any

import torch
from torch import Tensor
from tqdm import tqdm

from egr_gp import rewards
from egr_gp.config import Config
from egr_gp.env import RoverEnv
from egr_gp.features import counterfactual_features, feature_dim
from egr_gp.models import (
    ExactGPRewardModel,
    NeuralRewardModel,
    OracleRewardModel,
    SparseGPRewardModel,
)
from egr_gp.policies import PolicyEnsemble
from egr_gp.shaping import algorithm1, model_estimates

CHECKPOINT_FORMAT = "egr-gp-checkpoint-v1"
# Config sections that must match for a checkpoint to be continued (trainer.iterations may grow).
_FROZEN = ("env", "reward", "model")


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be continued (corrupt, foreign, or from another config)."""


class Trainer:
    """Trains N rover policies under the configured reward (see the module docstring).

    Args:
        cfg: the run's :class:`~egr_gp.config.Config` (validated).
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
        self.env = RoverEnv(cfg.env, batch_size=t.batch_size)
        self.env.reset(seed=t.seed)
        self.n = cfg.env.n_rovers
        self.k = cfg.reward.max_partners or max(self.n - 1, 1)
        self.world = (cfg.env.world_width, cfg.env.world_height)
        gen = torch.Generator().manual_seed(t.seed + 1)
        self.policy = PolicyEnsemble(
            self.n, hidden=t.hidden, layers=t.layers, init_log_std=t.init_log_std, generator=gen
        )
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=t.lr)
        self.sampler = torch.Generator().manual_seed(t.seed + 2)
        self.model = self._make_model()
        self._refits = cfg.model.refit_iterations(t.iterations)
        has_std = cfg.reward.kind == "egr"
        self._map_at = set(t.map_iterations()) if has_std else set()
        self.oracle = OracleRewardModel(min_dist=cfg.env.min_dist, score=cfg.env.score)
        self.iteration_index = 0
        self.rows: list[dict[str, float]] = []
        self.elapsed = 0.0

    def _make_model(self):
        r, m, seed = self.cfg.reward, self.cfg.model, self.cfg.trainer.seed
        dim = feature_dim(r.features.kind)
        if r.kind == "nn":
            return NeuralRewardModel(self.n, dim, dataclasses.replace(r.neural, seed=seed))
        if r.kind == "egr":
            if m.kind == "exact":
                return ExactGPRewardModel(self.n, dim, dataclasses.replace(m.exact(), seed=seed))
            return SparseGPRewardModel(self.n, dim, dataclasses.replace(m.sparse(), seed=seed))
        return None

    # -- the loop -------------------------------------------------------------------------------

    def run(self) -> list[dict[str, float]]:
        """Train from the current iteration to ``trainer.iterations``; returns the metric rows."""
        from torch.utils.tensorboard import SummaryWriter

        t = self.cfg.trainer
        writer = SummaryWriter(str(self.out / "tb"), purge_step=self.iteration_index or None)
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
                row = self.iteration()
                self.elapsed += time.perf_counter() - start
                row = {"iteration": it, **row, "wall_time": round(self.elapsed, 4)}
                self.rows.append(row)
                self.iteration_index = it + 1
                self._append_csv(row)
                if self.iteration_index in self._map_at:
                    self.save_posterior_maps()
                for key, value in row.items():
                    if key != "iteration":
                        writer.add_scalar(f"charts/{key}", value, it)
                bar.set_postfix(objective=f"{row['objective_mean']:.3f}")
                if (
                    self.iteration_index % t.checkpoint_every == 0
                    or self.iteration_index == t.iterations
                ):
                    self.save_checkpoint()
        finally:
            writer.close()
        self.evaluate()
        return self.rows

    def iteration(self) -> dict[str, float]:
        """One iteration: roll out, update the model, shape, policy-gradient step."""
        batch = self.rollout()
        model_stats = self.update_reward_model(batch)
        shaped, shaping_stats = self.shaped_rewards(batch)  # [B, T, N]
        loss = self.policy_gradient(batch, shaped)
        objective = batch["objective"]
        return {
            "objective_mean": float(objective.mean()),
            "objective_std": float(objective.std()) if objective.numel() > 1 else 0.0,
            "shaped_reward_mean": float(shaped.mean()),
            "g_mean": float(batch["g"].mean()),
            "loss": float(loss),
            "policy_std": float(self.policy.log_std.detach().exp().mean()),
            **self._poi_stats(batch["poi_best"]),
            **shaping_stats,
            **model_stats,
        }

    def _poi_stats(self, poi_best: Tensor) -> dict[str, float]:
        """POIs observed per episode and, where POI values differ (the concentric rings), the
        objective earned from the POIs of each value: ``objective_value5`` etc."""
        stats = {"pois_observed": float((poi_best > 0).sum(-1).float().mean())}
        values = self.env.values
        distinct = torch.unique(values)
        if distinct.numel() > 1:
            for v in distinct.tolist():
                share = (poi_best * (values == v)).sum(-1).mean()
                stats[f"objective_value{v:g}"] = float(share)
        return stats

    def rollout(self) -> dict[str, Tensor]:
        """B episodes. Returns positions ``[B, T+1, N, 2]``, obs after each step
        ``[B, T, N, 8]``, ``g`` ``[B, T]`` (G(z_t)), ``objective`` ``[B]``, ``poi_best``
        ``[B, P]`` (each POI's best score of the episode), ``log_prob``
        ``[B, T, N]`` and ``entropy`` ``[N]``."""
        obs = self.env.reset()
        obs_after, g, log_probs = [], [], []
        for _ in range(self.cfg.env.episode_length):
            actions, log_prob, entropy = self.policy.sample(obs, self.sampler)
            out = self.env.step(actions)
            obs = out.obs
            obs_after.append(obs)
            g.append(out.reward)
            log_probs.append(log_prob)
        return {
            "positions": self.env.trajectory.clone(),
            "obs": torch.stack(obs_after, dim=1),
            "g": torch.stack(g, dim=1),
            "objective": out.objective.clone(),
            "poi_best": self.env.best_scores.clone(),
            "log_prob": torch.stack(log_probs, dim=1),
            "entropy": entropy,
        }

    def update_reward_model(self, batch: dict[str, Tensor]) -> dict[str, float]:
        """Observe every step's features with the broadcast G; refit on the schedule."""
        if self.model is None:
            return {}
        b, steps = batch["g"].shape
        pos = batch["positions"][:, 1:].reshape(b * steps, self.n, 2)
        obs = batch["obs"].reshape(b * steps, self.n, 8)
        x, _, _ = counterfactual_features(
            self.cfg.reward.features,
            pos,
            obs,
            self.k,
            world=self.world,
            min_dist=self.cfg.env.min_dist,
        )
        y = batch["g"].reshape(1, b * steps).expand(self.n, -1)
        self.model.observe(x.transpose(0, 1).double(), y.double())
        if self.model.has_uncertainty and self.iteration_index + 1 in self._refits:
            self.model.fit()
        return {f"model_{k}": v for k, v in self.model.stats().items()}

    def shaped_rewards(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Per-step, per-rover rewards ``[B, T, N]`` of the configured kind."""
        r, env = self.cfg.reward, self.env
        b, steps = batch["g"].shape
        pos = batch["positions"]
        if r.kind in ("g", "d", "dpp"):
            g, g_minus, g_plus = self._true_counterfactuals(
                pos, need_plus=r.kind == "dpp", need_minus=r.kind != "g"
            )
            if r.kind == "g":
                return g.unsqueeze(-1).expand(b, steps, self.n), {}
            if r.kind == "d":
                return g.unsqueeze(-1) - g_minus, {}
            out = algorithm1(
                g.reshape(-1),
                g_minus.reshape(b * steps, self.n),
                g_plus.reshape(b * steps, self.n, self.k),
            )
            return out.reward.reshape(b, steps, self.n), {
                "partners_mean": float(out.partners.float().mean())
            }
        flat_pos = pos[:, 1:].reshape(b * steps, self.n, 2)
        flat_obs = batch["obs"].reshape(b * steps, self.n, 8)
        g_minus, g_plus, sigma = model_estimates(
            self.model,
            r.shaping(),
            r.features,
            flat_pos,
            flat_obs,
            world=self.world,
            min_dist=env.config.min_dist,
        )
        out = algorithm1(
            batch["g"].reshape(-1).double(),
            g_minus.double(),
            g_plus.double(),
            None if sigma is None else sigma,
            r.threshold,
        )
        stats = {"partners_mean": float(out.partners.float().mean())}
        if sigma is not None:
            stats["posterior_std_mean"] = float(sigma.mean())
        return out.reward.reshape(b, steps, self.n).float(), stats

    def _true_counterfactuals(self, positions: Tensor, *, need_minus: bool, need_plus: bool):
        """True ``G``, ``G(z_{-i})``, ``G(z_{+n})`` per step: ``[B, T]``, ``[B, T, N]``,
        ``[B, T, N, K]``, instantaneous or as increments of the running episode objective."""
        env, increment = self.env, self.cfg.reward.timing == "increment"
        start = 0 if (increment and env.config.include_start) else 1
        poi = (
            env.pois.unsqueeze(1),
            env.values.unsqueeze(1),
            env.radius.unsqueeze(1),
            env.coupling.unsqueeze(1),
        )
        cf = rewards.counterfactual_poi_scores(
            positions[:, start:],
            *poi,
            max_partners=self.k if need_plus else None,
            removed=need_minus,
            min_dist=env.config.min_dist,
            score=env.config.score,
        )

        def signal(per_poi: Tensor | None, time_dim: int) -> Tensor | None:
            if per_poi is None:
                return None
            if not increment:
                return per_poi.sum(-1)
            best = per_poi.cummax(dim=time_dim).values.sum(-1)  # running objective
            first = best.narrow(time_dim, 0, 1)
            prev = torch.cat(
                [
                    torch.zeros_like(first) if start == 1 else first,
                    best.narrow(time_dim, 0, best.shape[time_dim] - 1),
                ],
                dim=time_dim,
            )
            inc = best - prev
            return inc if start == 1 else inc.narrow(time_dim, 1, inc.shape[time_dim] - 1)

        return signal(cf.base, 1), signal(cf.removed, 1), signal(cf.added, 1)

    def policy_gradient(self, batch: dict[str, Tensor], shaped: Tensor) -> Tensor:
        """REINFORCE step on ``shaped`` ``[B, T, N]``; returns the loss."""
        t = self.cfg.trainer
        returns = torch.zeros_like(shaped)
        running = torch.zeros_like(shaped[:, 0])
        for step in range(shaped.shape[1] - 1, -1, -1):  # a loop over time, not over rovers
            running = shaped[:, step] + t.gamma * running
            returns[:, step] = running
        advantages = returns - returns.mean(0, keepdim=True)
        if t.normalize_advantages:
            advantages = advantages / (advantages.std() + 1e-8)
        loss = -(batch["log_prob"] * advantages).mean() - t.entropy_coef * batch["entropy"].mean()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return loss.detach()

    # -- outputs -------------------------------------------------------------------------------

    @torch.no_grad()
    def evaluate(self) -> Path:
        """One episode with the policies' mean actions; saves its trajectory and the plots."""
        from egr_gp.plotting import save_learning_curve, save_world_png

        env = RoverEnv(self.cfg.env, batch_size=1)
        obs = env.reset(seed=self.cfg.trainer.seed)
        for _ in range(self.cfg.env.episode_length):
            out = env.step(self.policy(obs))
            obs = out.obs
        path = self.out / "eval_trajectory.pt"
        torch.save(
            {
                "trajectory": env.trajectory[0],
                "pois": env.pois[0],
                "values": env.values[0],
                "radius": env.radius[0],
                "coupling": env.coupling[0],
                "objective": float(out.objective[0]),
            },
            path,
        )
        save_world_png(
            self.out / "trajectory.png",
            env.pois[0],
            env.values[0],
            env.radius[0],
            env.coupling[0],
            env.trajectory[0],
            world=self.world,
            title=f"{self.cfg.reward.kind}: evaluation episode, G = {float(out.objective[0]):.3f}",
        )
        save_learning_curve(
            self.out / "learning_curve.png", self.rows, title=f"reward = {self.cfg.reward.kind}"
        )
        return path

    def save_posterior_maps(self) -> Path:
        """Append this iteration's posterior maps to ``posterior_maps.pt`` (atomically)."""
        from egr_gp.analysis import posterior_maps

        n_max = min(int(self.env.coupling.max()) - 1, self.k)
        maps = posterior_maps(
            self.model,
            self.env,
            self.cfg.reward.features,
            self.k,
            n_max,
            self.cfg.trainer.map_resolution,
        )
        path = self.out / "posterior_maps.pt"
        saved = torch.load(path, weights_only=True) if path.exists() else {"snapshots": []}
        snaps = [s for s in saved["snapshots"] if s["iteration"] != self.iteration_index]
        snaps.append(
            {"iteration": self.iteration_index, "mean": maps.mean.half(), "std": maps.std.half()}
        )
        saved.update(
            xs=maps.xs,
            ys=maps.ys,
            pois=self.env.pois[0],
            values=self.env.values[0],
            radius=self.env.radius[0],
            snapshots=sorted(snaps, key=lambda s: s["iteration"]),
        )
        tmp = path.with_suffix(".tmp")
        torch.save(saved, tmp)
        os.replace(tmp, path)
        return path

    def _append_csv(self, row: dict[str, float]) -> None:
        path = self.out / "metrics.csv"
        new = not path.exists() or row["iteration"] == 0
        with open(path, "w" if new else "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(row))
            if new:
                w.writeheader()
            w.writerow(row)

    def _rewrite_csv(self) -> None:
        path = self.out / "metrics.csv"
        with open(path, "w", newline="") as f:
            if self.rows:
                w = csv.DictWriter(f, fieldnames=list(self.rows[0]))
                w.writeheader()
                w.writerows(self.rows)

    # -- checkpoints ----------------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "iteration": self.iteration_index,
            "elapsed": self.elapsed,
            "config": {k: _plain(getattr(self.cfg, k)) for k in _FROZEN},
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "model": None if self.model is None else self.model.state_dict(),
            "rng": {
                "sampler": self.sampler.get_state(),
                "env": self.env.generator.get_state(),
                "torch": torch.get_rng_state(),
            },
            "rows": self.rows,
        }

    def save_checkpoint(self) -> Path:
        """Write ``checkpoints/last.pt`` atomically (a kill mid-write keeps the previous one)."""
        path = self.out / "checkpoints" / "last.pt"
        path.parent.mkdir(exist_ok=True)
        tmp = path.with_suffix(".tmp")
        torch.save(self.state(), tmp)
        os.replace(tmp, path)
        return path

    def load_checkpoint(self, path: str | Path) -> None:
        """Continue from a checkpoint; raises :class:`CheckpointError` with a clear message."""
        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"no checkpoint to resume at {path}")
        try:
            state = torch.load(path, weights_only=True)
        except Exception as e:  # noqa: BLE001 - any unpickling failure means "not ours or corrupt"
            raise CheckpointError(
                f"{path} is not a readable egr-gp checkpoint ({type(e).__name__}: "
                f"{str(e).splitlines()[0][:200]})"
            ) from None
        if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
            raise CheckpointError(
                f"{path} is not an egr-gp checkpoint (format {CHECKPOINT_FORMAT} expected)"
            )
        for key in _FROZEN:
            ours = _plain(getattr(self.cfg, key))
            if state["config"][key] != ours:
                diff = sorted(
                    k
                    for k in set(ours) | set(state["config"][key])
                    if ours.get(k) != state["config"][key].get(k)
                )
                raise CheckpointError(
                    f"{path} was made with a different {key} config "
                    f"(fields {', '.join(f'{key}.{d}' for d in diff)}); resume with the same config"
                )
        self.policy.load_state_dict(state["policy"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.model is not None:
            self.model.load_state_dict(state["model"])
        self.sampler.set_state(state["rng"]["sampler"])
        self.env.generator.set_state(state["rng"]["env"])
        torch.set_rng_state(state["rng"]["torch"])
        self.iteration_index, self.elapsed = int(state["iteration"]), float(state["elapsed"])
        self.rows = list(state["rows"])
        self._rewrite_csv()  # drop rows a killed run wrote after its last checkpoint


def _plain(section: Any) -> dict[str, Any]:
    """A config section as plain, comparable, checkpoint-safe containers."""

    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, float) and math.isinf(v):
            return str(v)
        return v

    return conv(section)
