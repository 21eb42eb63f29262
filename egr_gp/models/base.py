"""The reward-model interface every caller relies on, and its input checks.

A :class:`RewardModel` is a batch of A independent models of the broadcast system reward, one per
agent. Callers (the model counterfactual source, the trainer's checkpoints, the posterior maps,
the BoTorch adapter) use only what is declared here; the class docstring states the contract a
new model (registered with :func:`~egr_gp.models.registry.register_reward_model`) must keep.

Shapes: A agents, S observations, Q queries, D feature dimensions.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import torch
from torch import Tensor

from egr_gp.domain.checks import all_finite


class RewardModel(ABC):
    """A batch of A independent models of the system reward, one per agent.

    **Construction** (what the trainer calls, ``egr_gp.training.trainer``, once per seed; a
    resumed run builds it the same way, then loads the checkpoint into it)::

        model = cls(n_agents, dim, config, seed=seed, device=device)

    * ``n_agents``: A = N, the rovers of one seed (each seed of ``trainer.seed_batch`` gets its
      own model);
    * ``dim``: D, the feature map's ``dim`` (``reward.features.kind``); features lie in
      ``[0, 1]^D`` for the shipped maps;
    * ``config``: the run's ``model`` node, an instance of the config dataclass registered
      with the model's kind (its range checks already passed);
    * ``seed``: the run's seed (``trainer.seed``, or the seed's own with a seed axis). Every
      random draw of the model should come from generators seeded by it (same seed, same
      results; the trainer seeds torch's global generator too, but a model's own generators
      keep it independent of what else draws from there);
    * ``device``: the ``torch.device`` of ``trainer.device``; the model keeps its tensors
      there (``_check_x`` moves inputs there).

    The constructor calls ``super().__init__(n_agents, dim, device, seed=seed)`` (which sets
    ``n_agents``, ``dim``, ``seed``, ``device``, ``n_seen`` and ``n_fits``) and should refuse a bad
    config with a ValueError naming ``model.<field>`` (the config checks also run the
    ``validate`` function registered with the kind before any training).

    **Per iteration** the trainer (through
    :class:`~egr_gp.shaping.model_counterfactuals.ModelCounterfactuals`) calls

    * :meth:`observe` once with every step of the B worlds: ``x [A, B T, D]`` float64 (each
      agent's features) and ``y [A, B T]`` float64 (the broadcast G, the same for every
      agent). The model refits on its own schedule inside ``observe`` (e.g. every
      ``fit_every`` calls) and counts its fits in ``n_fits``; the trainer never calls
      :meth:`fit` and logs a refit when ``n_fits`` grows;
    * :meth:`stats` after each ``observe``: floats logged as ``model_<key>`` columns of
      ``metrics.csv`` (the same keys every call);
    * :meth:`predict` under ``torch.no_grad()`` on float64 queries ``[A, Q, D]`` (Q: every
      world-step's ``z_{-i}``, ``z_{+n}`` and with ``reward.estimated_g`` ``z``), returning
      float64 ``(mean [A, Q], std [A, Q])`` in reward units; a model without uncertainty sets
      ``has_uncertainty = False`` (its std is ignored: Algorithm 1 on the mean, like the
      neural baseline). With uncertainty, :meth:`prior_std` (``[A]``) and
      :attr:`reward_scale` enter the optimism's std transform and ``reward.std_units``;
    * at ``trainer.posterior_maps``, :meth:`predict` on a grid of each rover alone and with
      imagined partners (``posterior_maps.pt``).

    :meth:`posterior_block` (BoTorch's acquisition, differentiable in ``x``) has a default from
    ``predict``. **Checkpoints**: :meth:`state_dict` returns tensors, numbers and containers of
    them (loaded with ``weights_only=True``), everything needed to continue exactly (data held,
    hyperparameters, generator states); :meth:`load_state_dict` restores it into a freshly
    constructed model and raises a ValueError for another model's state (the trainer turns it
    into a checkpoint error). Declare :attr:`kind` and :attr:`state_keys` and call
    :meth:`_check_state` first, so that another kind's state is named as such.

    Attributes:
        kind: the model's name in messages (its registered kind).
        state_keys: the keys of its ``state_dict`` (to tell a state of another kind by name).
        n_agents: A.
        dim: D, the feature dimension.
        seed: the seed the model was built with.
        has_uncertainty: whether ``predict``'s std is meaningful (GPs) or identically 0.
        n_seen: observations ingested per agent so far.
        n_fits: hyperparameter fits so far (by ``fit()`` or the model's own schedule).
        device: where the model's tensors live (inputs are moved there).
    """

    kind: ClassVar[str] = ""
    state_keys: ClassVar[tuple[str, ...]] = ()
    has_uncertainty: bool = True

    def __init__(
        self, n_agents: int, dim: int, device: torch.device | str = "cpu", *, seed: int = 0
    ) -> None:
        if isinstance(n_agents, bool) or not isinstance(n_agents, int) or n_agents < 1:
            raise ValueError(f"n_agents must be an integer >= 1, got {n_agents!r}")
        if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
            raise ValueError(f"dim must be an integer >= 1, got {dim!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.n_agents, self.dim, self.seed = n_agents, dim, seed
        self.device = torch.device(device)
        self.n_seen = 0
        self.n_fits = 0

    @abstractmethod
    def observe(self, x: Tensor, y: Tensor) -> None:
        """Ingest observations (and refit on the model's schedule, if it has one).

        Args:
            x: ``[A, S, D]`` features; y: ``[A, S]`` broadcast rewards.
        """

    @abstractmethod
    def fit(self) -> None:
        """(Re)learn hyperparameters from the data held."""

    @abstractmethod
    def predict(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior mean and std of the reward.

        Args:
            x: ``[A, Q, D]``.

        Returns:
            ``(mean [A, Q], std [A, Q])``, in reward units.
        """

    def predict_mean(self, x: Tensor) -> Tensor:
        """``[A, Q]`` the posterior mean alone at ``x [A, Q, D]``: :meth:`predict`'s mean, to
        the bit (a model whose std costs more than its mean skips the std)."""
        return self.predict(x)[0]

    def posterior_block(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Joint posterior of q points per batch entry and agent, differentiable in ``x``
        (what BoTorch's acquisition optimisers need; ``predict`` is the fast path without).

        Args:
            x: ``[b, A, q, D]`` (BoTorch's batched-model layout: agents second to last).

        Returns:
            ``(mean [b, A, q], covariance [b, A, q, q])`` in reward units. This default, for
            models without a joint posterior, has a diagonal covariance of ``predict``'s std.
        """
        b, a, q, d = x.shape
        mean, std = self.predict(x.permute(1, 0, 2, 3).reshape(a, b * q, d))
        mean = mean.reshape(a, b, q).transpose(0, 1)
        var = std.square().reshape(a, b, q).transpose(0, 1)
        return mean, torch.diag_embed(var)

    def noise_variance(self) -> Tensor:
        """``[A]`` observation-noise variance of the reward (reward units); 0 without a model
        of the noise."""
        return torch.zeros(self.n_agents, dtype=torch.float64, device=self.device)

    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly (tensors, numbers, containers of them: the
        checkpoint loads it with ``weights_only=True``)."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""

    def prior_std(self) -> Tensor:
        """``[A]`` prior std of the reward (reward units): the std far from any data."""
        return torch.zeros(self.n_agents, dtype=torch.float64, device=self.device)

    @property
    def reward_scale(self) -> float:
        """The unit the model measures rewards in (a GP's targets are divided by it)."""
        return 1.0

    def stats(self) -> dict[str, float]:
        """Scalars worth logging (observations held, mean lengthscale, noise, ...)."""
        return {"n_seen": float(self.n_seen)}

    # -- checks -------------------------------------------------------------------------------

    def _check_x(self, x: Tensor, name: str = "x") -> Tensor:
        if not isinstance(x, Tensor):  # lists and arrays: float64, not torch's float32 default
            x = torch.as_tensor(x, dtype=torch.float64)
        x = x.to(self.device)
        if x.ndim != 3 or x.shape[0] != self.n_agents or x.shape[2] != self.dim:
            raise ValueError(
                f"{name} must have shape [A, S, D] = [{self.n_agents}, S, {self.dim}], "
                f"got {tuple(x.shape)}"
            )
        if not all_finite(x):
            raise ValueError(f"{name} must be finite (no NaN or inf)")
        return x

    def _check_xy(self, x: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
        x = self._check_x(x)
        if not isinstance(y, Tensor):  # a list of 1e150 would be inf in torch's default float32
            y = torch.as_tensor(y, dtype=torch.float64)
        y = y.to(self.device)
        if y.shape != x.shape[:2]:
            raise ValueError(
                f"y must have shape [A, S] = {tuple(x.shape[:2])}, got {tuple(y.shape)}"
            )
        if not all_finite(y):
            narrow = y.is_floating_point() and y.dtype != torch.float64
            hint = (
                f"; a {y.dtype} tensor holds |y| <= {torch.finfo(y.dtype).max:.3g} and turns "
                "larger values into inf: pass float64 rewards"
                if narrow and bool(torch.isinf(y).any())
                else ""
            )
            raise ValueError(
                f"y must be finite (no NaN or inf): the reward model refuses non-finite "
                f"targets{hint}"
            )
        return x, y

    def _check_state(self, state: dict[str, Any]) -> None:
        """Refuse a state_dict of another model kind (by its keys, :attr:`state_keys` of every
        RewardModel class) with a ValueError."""
        if not isinstance(state, dict):
            raise ValueError(f"state_dict must be a dict, got {type(state).__name__}")
        kind = self.kind or type(self).__name__
        missing = [k for k in self.state_keys if k not in state]
        if not missing:
            return
        for other in _subclasses(RewardModel):
            keys = other.state_keys
            if other.kind != self.kind and keys and all(k in state for k in keys):
                raise ValueError(
                    f"state_dict is a {other.kind} reward model's, not a {kind} one's "
                    f"(model kind differs: {other.kind} != {kind})"
                )
        raise ValueError(f"state_dict is no {kind} reward model's: it lacks {missing}")

    def _check_state_tensor(self, name: str, t: Any, dims: tuple[str | int | None, ...]) -> None:
        """Refuse ``state[name]`` unless it is a finite tensor of shape ``dims``: ``"A"`` this
        model's agent count, ``"D"`` its feature dim, an int that size, None any size."""
        layout = "[" + ", ".join("*" if d is None else str(d) for d in dims) + "]"
        if not isinstance(t, Tensor) or t.ndim != len(dims):
            got = tuple(t.shape) if isinstance(t, Tensor) else type(t).__name__
            raise ValueError(f"state_dict {name} must be a {layout} tensor, got {got}")
        for i, d in enumerate(dims):
            if d == "A" and t.shape[i] != self.n_agents:
                raise ValueError(
                    f"state_dict holds {t.shape[i]} agents ({name} {tuple(t.shape)}), this "
                    f"model n_agents = {self.n_agents}: the agent count differs"
                )
            if d == "D" and t.shape[i] != self.dim:
                raise ValueError(
                    f"state_dict holds feature dim {t.shape[i]} ({name} {tuple(t.shape)}), this "
                    f"model dim = {self.dim}: the feature dim differs"
                )
            if isinstance(d, int) and t.shape[i] != d:
                raise ValueError(
                    f"state_dict {name} must be {layout}, got {tuple(t.shape)} "
                    f"(dimension {i}: {t.shape[i]} != {d})"
                )
        check_state_finite(name, t)


def _subclasses(cls: type) -> list[type]:
    """Every subclass of ``cls`` defined so far, depth first in definition order."""
    out = []
    for sub in cls.__subclasses__():
        out += [sub, *_subclasses(sub)]
    return out


def check_state_shape(name: str, t: Any, shape: tuple[int | None, ...]) -> None:
    """Refuse ``state[name]`` unless it is a finite tensor of ``shape`` (None: any size)."""
    layout = "[" + ", ".join("*" if d is None else str(d) for d in shape) + "]"
    ok = isinstance(t, Tensor) and t.ndim == len(shape)
    if not ok or any(d is not None and t.shape[i] != d for i, d in enumerate(shape)):
        got = tuple(t.shape) if isinstance(t, Tensor) else type(t).__name__
        raise ValueError(f"state_dict {name} must be a {layout} tensor, got {got}")
    check_state_finite(name, t)


def check_state_finite(name: str, value: Any) -> None:
    """Refuse NaN or inf in ``value`` (a tensor, a number, or dicts, lists and tuples of them),
    naming the key (``name[key]...``) that holds it."""
    if isinstance(value, Tensor):
        if (value.is_floating_point() or value.is_complex()) and not bool(
            torch.isfinite(value).all()
        ):
            raise ValueError(f"state_dict {name} must be finite (no NaN or inf)")
    elif isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"state_dict {name} must be finite (no NaN or inf), got {value!r}")
    elif isinstance(value, dict):
        for key, v in value.items():
            check_state_finite(f"{name}[{key!r}]", v)
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            check_state_finite(f"{name}[{i}]", v)


def check_state_count(name: str, value: Any, at_most: int | None = None) -> int:
    """``value`` if it is an integer in ``[0, at_most]``, else a ValueError naming ``name``."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int)
        or value < 0
        or (at_most is not None and value > at_most)
    ):
        bound = f"in [0, {at_most}]" if at_most is not None else ">= 0"
        raise ValueError(f"state_dict {name} must be an integer {bound}, got {value!r}")
    return value


def check_state_scale(name: str, value: Any) -> None:
    """Refuse a reward scale (a number or a tensor of them) that is not finite and > 0."""
    t = value if isinstance(value, Tensor) else None
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = (
        bool(torch.isfinite(t).all() and (t > 0).all())
        if t is not None and t.is_floating_point()
        else number and math.isfinite(value) and value > 0
    )
    if not ok:
        got = f"a {t.dtype} tensor" if t is not None else repr(value)
        raise ValueError(f"state_dict {name} must be finite and > 0, got {got}")


def check_generator_state(name: str, given: Any, generator: torch.Generator) -> None:
    """Refuse a generator state unlike ``generator``'s own (a uint8 tensor of its size)."""
    want = generator.get_state()
    if not isinstance(given, Tensor) or given.dtype != torch.uint8 or given.shape != want.shape:
        got = (
            f"a {given.dtype} tensor of shape {tuple(given.shape)}"
            if isinstance(given, Tensor)
            else type(given).__name__
        )
        raise ValueError(
            f"state_dict {name} must be a generator state (uint8, shape {tuple(want.shape)}), "
            f"got {got}"
        )


def check_module_state(name: str, given: Any, module: torch.nn.Module) -> None:
    """Refuse a module state_dict ``given`` whose keys or tensor shapes differ from ``module``'s
    (another kernel, another network size), naming the first difference, or that holds NaN or
    inf where ``module`` holds a finite value (a constraint's bound of inf stays allowed)."""
    if not isinstance(given, dict):
        raise ValueError(f"state_dict {name} must be a dict, got {type(given).__name__}")
    expected = module.state_dict()
    missing = sorted(set(expected) - set(given))
    extra = sorted(set(given) - set(expected))
    if missing or extra:
        raise ValueError(
            f"state_dict {name} is another configuration's (missing {missing[:3]}, unexpected "
            f"{extra[:3]}): e.g. another kernel or network size"
        )
    for key, want in expected.items():
        got = given[key]
        if isinstance(want, Tensor) and (not isinstance(got, Tensor) or got.shape != want.shape):
            shape = tuple(got.shape) if isinstance(got, Tensor) else type(got).__name__
            raise ValueError(
                f"state_dict {name}[{key!r}] has shape {shape}, this model's {tuple(want.shape)}"
            )
        if isinstance(want, Tensor) and got.is_floating_point():
            if bool((~torch.isfinite(got) & (got != want.to(got.device, got.dtype))).any()):
                raise ValueError(f"state_dict {name}[{key!r}] must be finite (no NaN or inf)")
