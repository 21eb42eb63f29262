"""A reward model of your own: a GPyTorch exact GP with a Matern-1/2 kernel, trained with EGR.

egr_gp ships exact and sparse GPs with RBF, Matern-5/2 and RQ kernels. This script writes a
different one in a few dozen lines -- a batched GPyTorch ``ExactGP`` (one GP per rover) with an
ARD Matern-1/2 (exponential) kernel over a bounded random memory, refitted by Adam on the exact
marginal likelihood and predicting in closed form from a cached Cholesky factor -- registers it
as ``model=matern12``, registers the method ``egr_matern12`` (EGR's reward rule with that
model), and trains it on the demo world::

    python examples/custom_reward_model.py [run directory]

Nothing in egr_gp is edited: the model is a class and one ``register_reward_model`` call, the
method one ``register_method`` call, and the run goes through the same configuration, checks and
outputs as ``egr-train``. The class follows the constructor contract written in
``egr_gp.models.base.RewardModel``'s docstring.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import gpytorch
import torch
from torch import Tensor

from egr_gp.models import RewardModel, register_reward_model
from egr_gp.models.gp import fit_due
from egr_gp.training import register_method, train


@dataclass
class Matern12Config:
    """The model's settings: ``model.<field>=...`` on the command line or in ``train``.

    Attributes:
        kind: the option's name (``model=matern12``).
        capacity: points held per rover (a uniform random subset of everything observed).
        fit_every, fit_growth: refit the hyperparameters after ``fit_every`` ``observe`` calls
            (iterations), each interval ``fit_growth`` times the previous
            (:func:`egr_gp.models.gp.fit_due`; the experiments set both, as for the GPs that
            egr_gp ships).
        fit_steps, lr: Adam on the exact marginal likelihood.
        noise_floor: lower bound of the noise variance (unit reward scale).
    """

    kind: str = "matern12"
    capacity: int = 128
    fit_every: int = 5
    fit_growth: float = 1.0
    fit_steps: int = 25
    lr: float = 0.05
    noise_floor: float = 1e-4


def validate_matern12(cfg: Matern12Config) -> None:
    """Range checks, run by the config checks before training (one line naming the field)."""
    for name in ("capacity", "fit_steps"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"model.{name} must be >= 1, got {getattr(cfg, name)!r}")
    if cfg.fit_every < 0:
        raise ValueError(f"model.fit_every must be >= 0, got {cfg.fit_every!r}")
    if not cfg.fit_growth >= 1:
        raise ValueError(f"model.fit_growth must be >= 1, got {cfg.fit_growth!r}")
    if not cfg.lr > 0:
        raise ValueError(f"model.lr must be > 0, got {cfg.lr!r}")


class Matern12ExactGP(gpytorch.models.ExactGP):
    """A batch of A exact GPs (zero mean, ARD Matern-1/2 kernel), the GPyTorch way."""

    def __init__(self, x: Tensor, y: Tensor, n_agents: int, dim: int, noise_floor: float):
        batch = torch.Size([n_agents])
        likelihood = gpytorch.likelihoods.GaussianLikelihood(
            batch_shape=batch, noise_constraint=gpytorch.constraints.GreaterThan(noise_floor)
        )
        super().__init__(x, y, likelihood)
        self.mean_module = gpytorch.means.ZeroMean(batch_shape=batch)
        self.covar_module = gpytorch.kernels.ScaleKernel(
            gpytorch.kernels.MaternKernel(nu=0.5, ard_num_dims=dim, batch_shape=batch),
            batch_shape=batch,
        )
        self.covar_module.base_kernel.lengthscale = 0.3
        self.likelihood.noise = 0.01

    def forward(self, x: Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


class Matern12RewardModel(RewardModel):
    """One Matern-1/2 exact GP per rover over a bounded random memory of (features, G)."""

    kind = "matern12"
    state_keys = ("gp", "x", "y", "y_scale", "n_seen", "calls", "n_fits", "generator")

    def __init__(
        self,
        n_agents: int,
        dim: int,
        config: Matern12Config | None = None,
        *,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__(n_agents, dim, device, seed=seed)
        self.config = cfg = config or Matern12Config()
        validate_matern12(cfg)
        self.x = torch.zeros(n_agents, 0, dim, dtype=torch.float64, device=self.device)
        self.y = torch.zeros(n_agents, 0, dtype=torch.float64, device=self.device)
        self.gp = Matern12ExactGP(None, None, n_agents, dim, cfg.noise_floor)
        self.gp = self.gp.to(device=self.device, dtype=torch.float64)
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self.y_scale, self.calls = 1.0, 0
        self._stale = True  # the cached Cholesky factor is out of date

    def observe(self, x: Tensor, y: Tensor) -> None:
        """x ``[A, S, D]``, y ``[A, S]``: keep a uniform random ``capacity`` of all points."""
        x, y = self._check_xy(x, y)
        self.x = torch.cat([self.x, x.double()], dim=1)
        self.y = torch.cat([self.y, y.double()], dim=1)
        if self.x.shape[1] > self.config.capacity:
            idx = torch.randperm(self.x.shape[1], generator=self.generator, device=self.device)
            keep = idx[: self.config.capacity]
            self.x, self.y = self.x[:, keep], self.y[:, keep]
        self.n_seen += x.shape[1]
        self.calls += 1
        self._stale = True
        if fit_due(self.calls, self.config.fit_every, self.config.fit_growth):
            self.fit()

    def fit(self) -> None:
        """Adam on the exact marginal likelihood of the held points (targets in unit scale)."""
        if self.x.shape[1] < 2:
            return
        self.y_scale = float(self.y.square().mean().sqrt()) or 1.0
        self.gp.set_train_data(self.x, self.y / self.y_scale, strict=False)
        self.gp.train()
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(self.gp.likelihood, self.gp)
        optimizer = torch.optim.Adam(self.gp.parameters(), lr=self.config.lr)
        for _ in range(self.config.fit_steps):
            optimizer.zero_grad()
            loss = -mll(self.gp(self.x), self.y / self.y_scale).sum()
            loss.backward()
            optimizer.step()
        self.gp.eval()
        self.n_fits += 1
        self._stale = True

    def predict(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """x ``[A, Q, D]`` -> posterior ``(mean, std)``, each ``[A, Q]``, in reward units.

        The exact GP's posterior in closed form from the GPyTorch kernel and a Cholesky factor
        cached until the data or the hyperparameters change (the trainer asks for thousands of
        points per iteration; GPyTorch's own prediction path builds their joint covariance).
        """
        x = self._check_x(x).double()
        if self.x.shape[1] == 0:
            mean = torch.zeros(x.shape[:2], dtype=torch.float64, device=self.device)
            return mean, self.prior_std()[:, None].expand_as(mean)
        kernel = self.gp.covar_module
        with torch.no_grad():
            if self._stale:
                n = self.x.shape[1]
                noise = self.gp.likelihood.noise.reshape(self.n_agents, 1, 1)
                eye = torch.eye(n, dtype=torch.float64, device=self.device)
                k_xx = kernel(self.x).to_dense() + noise * eye  # [A, S, S]
                self._chol = torch.linalg.cholesky(k_xx)
                self._alpha = torch.cholesky_solve(
                    (self.y / self.y_scale).unsqueeze(-1), self._chol
                )
                self._stale = False
            means, variances = [], []
            for chunk in x.split(512, dim=1):  # small blocks: [A, 512, S] at a time
                k_qx = kernel(chunk, self.x).to_dense()
                means.append((k_qx @ self._alpha).squeeze(-1))
                v = torch.linalg.solve_triangular(self._chol, k_qx.transpose(-1, -2), upper=False)
                variances.append(kernel.outputscale[:, None] - v.square().sum(-2))
        mean, var = torch.cat(means, dim=1), torch.cat(variances, dim=1).clamp_min(0)
        return mean * self.y_scale, var.sqrt() * self.y_scale

    def prior_std(self) -> Tensor:
        """``[A]``: sqrt(outputscale) in reward units (the std far from any data)."""
        return self.gp.covar_module.outputscale.detach().sqrt() * self.y_scale

    @property
    def reward_scale(self) -> float:
        return self.y_scale

    def noise_variance(self) -> Tensor:
        return self.gp.likelihood.noise.detach().reshape(self.n_agents) * self.y_scale**2

    def stats(self) -> dict[str, float]:
        ls = self.gp.covar_module.base_kernel.lengthscale.detach()
        return {
            "n_seen": float(self.n_seen),
            "n_held": float(self.x.shape[1]),
            "matern12_lengthscale": float(ls.mean()),
            "reward_scale": self.y_scale,
        }

    def state_dict(self) -> dict:
        return {
            "gp": {k: v.detach().clone() for k, v in self.gp.state_dict().items()},
            "x": self.x.clone(),
            "y": self.y.clone(),
            "y_scale": self.y_scale,
            "n_seen": self.n_seen,
            "calls": self.calls,
            "n_fits": self.n_fits,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        self._check_state(state)  # another kind's state is refused, naming it
        self._check_state_tensor("x", state["x"], ("A", None, "D"))
        self.gp.load_state_dict(state["gp"], strict=False)
        self.x, self.y = state["x"].to(self.device), state["y"].to(self.device)
        self.y_scale, self.n_seen = float(state["y_scale"]), int(state["n_seen"])
        self.calls, self.n_fits = int(state["calls"]), int(state["n_fits"])
        self.generator.set_state(state["generator"])
        self._stale = True


# the model as `model=matern12`, and the method that pairs it with EGR's rule
register_reward_model(
    "matern12", config=Matern12Config, model=Matern12RewardModel, validate=validate_matern12
)
register_method("egr_matern12", reward="egr", model="matern12")


def main() -> int:
    run_dir = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/custom_reward_model")
    overrides = [
        "experiment=demo",
        "method=egr_matern12",
        "trainer.iterations=30",
        "trainer.checkpoint_every=10",
        "trainer.posterior_maps=[]",
        "trainer.threads=1",
        "trainer.progress=false",
    ]
    start = time.perf_counter()
    rows = train(overrides, run_dir)
    seconds = time.perf_counter() - start
    first = sum(r["objective_mean"] for r in rows[:5]) / 5
    last = sum(r["objective_mean"] for r in rows[-5:]) / 5
    print(f"model: {Matern12RewardModel.__name__} (model.kind=matern12, method=egr_matern12)")
    print(f"iterations: {len(rows)} in {seconds:.1f} s; run directory: {run_dir}")
    print(f"objective_mean: {first:.3f} over the first 5 iterations, {last:.3f} over the last 5")
    print(f"Matern-1/2 lengthscale after training: {rows[-1]['model_matern12_lengthscale']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
