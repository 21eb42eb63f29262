"""The trainer's outputs and checkpoints, per seed: the evaluation episode, the posterior maps,
each seed's checkpoint (what a run of that seed alone saves: its slice of the stacked policies
and of Adam's moments, its reward model, its generators, its rows) and their loading.

:class:`TrainerIO` is a base of :class:`~egr_gp.training.trainer.Trainer` (it reads the trainer's
attributes: ``cfg``, ``seeds``, ``outs``, ``env``, ``policy``, ``optimizer``, ``models``,
``samplers``, ``seed_rows``, ``iteration_index``, ``elapsed``).
"""

from __future__ import annotations

import logging
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import torch

from egr_gp.domain.env import RoverEnv
from egr_gp.training import checkpoint
from egr_gp.training.outputs import append_posterior_maps, rewrite_metrics, save_evaluation

CheckpointError = checkpoint.CheckpointError
log = logging.getLogger("egr_gp.training.trainer")


class TrainerIO:
    """Evaluation, posterior maps and checkpoints of every seed of a trainer."""

    # -- outputs -------------------------------------------------------------------------------

    @torch.no_grad()
    def evaluate(self) -> list[Path]:
        """One episode per seed with its policies' mean actions; saves its trajectory and the
        plots into the seed's directory."""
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

    # -- checkpoints ----------------------------------------------------------------------------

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
                self.optimizer.load_state_dict(_cat_optimizer([st["optimizer"] for st in states]))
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


def _cat_optimizer(states: list[dict[str, Any]]) -> dict[str, Any]:
    """Adam states of the seeds' policies as the state of the stacked policies."""
    first = states[0]
    return {
        "state": {
            i: {
                m: v if m == "step" else torch.cat([st["state"][i][m] for st in states])
                for m, v in first["state"][i].items()
            }
            for i in first["state"]
        },
        "param_groups": first["param_groups"],
    }
