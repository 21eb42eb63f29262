"""Argument checks shared by the public domain functions.

Every public function of :mod:`egr_gp.domain.rewards` and :mod:`egr_gp.domain.sensors` converts
its inputs here and raises a ``ValueError`` that names the offending argument and says what was
expected. The batched environment validates once at construction and then calls the unchecked
kernels, so these checks (which synchronise on ``.all()``) never run in the hot path.

:func:`finite_flag` and :func:`all_finite` are the exception: the finiteness check the hot paths
share (Algorithm 1's inputs, the models' queries and observations), from one min/max pass.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

SCORES = ("mean_closest", "closest_sq")
# couplings are held at most this (any coupling above the number of rovers scores 0)
MAX_COUPLING = 2**31 - 1


def as_points(x: Any, name: str, dtype: torch.dtype | None = None) -> torch.Tensor:
    """Convert ``x`` to a floating tensor of shape ``[..., n_points, 2]`` with finite entries.

    Args:
        x: array-like of points; numpy arrays, torch tensors and nested lists are accepted.
        name: argument name used in error messages.
        dtype: target dtype; by default the input's floating dtype (integers become the torch
            default dtype; float16 and bfloat16 become float32, whose range the squared
            distances and the sums of the scores need).

    Returns:
        A tensor of shape ``[..., n_points, 2]``.
    """
    t = to_tensor(x, name)
    if dtype is None:
        dtype = t.dtype if t.is_floating_point() else torch.get_default_dtype()
        if torch.finfo(dtype).bits < 32:
            dtype = torch.float32
    t = t.to(dtype)
    if t.ndim < 2 or t.shape[-1] != 2:
        raise ValueError(
            f"{name} must have shape [..., n_points, 2] (2-D points), got {tuple(t.shape)}"
        )
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return t


def as_per_poi(
    x: Any,
    name: str,
    n_pois: int,
    dtype: torch.dtype,
    *,
    minimum: float | None = None,
    strict: bool = False,
) -> torch.Tensor:
    """Convert a scalar or per-POI quantity to ``[..., P]`` and check its range.

    Args:
        x: a scalar, or an array whose last dimension is P (or 1); leading dimensions are batch
            dimensions that must broadcast with those of the positions.
        name: argument name used in error messages.
        n_pois: P, the number of POIs.
        dtype: result dtype.
        minimum: lower bound of the allowed range, if any.
        strict: whether the bound is exclusive (``x > minimum``) or inclusive (``x >= minimum``).

    Returns:
        A tensor of shape ``[..., P]`` (an expanded view where possible).
    """
    t = to_tensor(x, name).to(dtype)
    if t.ndim == 0:
        t = t.reshape(1)
    if t.shape[-1] not in (1, n_pois):
        raise ValueError(
            f"{name} must be a scalar or have a last dimension of P = {n_pois} (one per POI), "
            f"got shape {tuple(t.shape)}"
        )
    t = t.expand(*t.shape[:-1], n_pois)
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    if minimum is not None:
        bad = (t <= minimum) if strict else (t < minimum)
        if bool(bad.any()):
            op = ">" if strict else ">="
            raise ValueError(f"{name} must be {op} {minimum:g}, got min {t.min().item():g}")
    return t


def as_coupling(x: Any, n_pois: int, name: str = "coupling") -> torch.Tensor:
    """Convert the coupling to an integer tensor ``[..., P]`` with every entry >= 1.

    Coupling above the number of rovers is legal: such a POI can never be observed and scores 0.
    Any coupling is held at most :data:`MAX_COUPLING` (a POI needing that many rovers is
    unobservable all the same), so that huge values neither overflow nor index out of range.
    """
    if isinstance(x, torch.Tensor):
        raw = x.to(torch.float64)
    else:
        try:  # through float64: Python ints beyond int64 (10**19) are not an error
            raw = torch.as_tensor(np.asarray(x, dtype=np.float64))
        except (TypeError, ValueError) as e:
            raise ValueError(
                f"{name} must be numeric array-like, got {type(x).__name__}: {e}"
            ) from None
    if not bool(torch.isfinite(raw).all()) or bool((raw != raw.round()).any()):
        raise ValueError(f"{name} must be a whole number of rovers (an integer >= 1)")
    c = as_per_poi(raw, name, n_pois, torch.float64, minimum=1)
    return c.clamp(max=MAX_COUPLING).to(torch.long)


def check_score(score: str) -> str:
    if score not in SCORES:
        raise ValueError(f"score must be one of {SCORES}, got {score!r}")
    return score


def check_positive(x: float, name: str) -> float:
    if not isinstance(x, (int, float)) or not np.isfinite(x) or x <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {x!r}")
    return float(x)


def check_max_partners(n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"max_partners must be an integer >= 1, got {n!r}")
    return int(n)


def broadcast_batch(shapes: dict[str, torch.Size]) -> torch.Size:
    """The broadcast of the named batch shapes, or a ValueError listing them."""
    try:
        return torch.broadcast_shapes(*shapes.values())
    except RuntimeError:
        listed = ", ".join(f"{k} {tuple(v)}" for k, v in shapes.items())
        raise ValueError(f"batch dimensions do not broadcast: {listed}") from None


def to_tensor(x: Any, name: str) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x
    try:
        return torch.as_tensor(np.asarray(x))
    except (TypeError, ValueError) as e:
        raise ValueError(
            f"{name} must be numeric array-like, got {type(x).__name__}: {e}"
        ) from None


# dtypes whose min and max one aminmax pass computes (NaN propagates into both)
_MINMAX_DTYPES = (torch.float64, torch.float32)


def finite_flag(x: torch.Tensor, allow_minus_inf: bool = False) -> torch.Tensor:
    """A 0-dim bool tensor: ``torch.isfinite(x).all()`` (with ``allow_minus_inf``: no NaN and no
    +inf), without waiting for the device. For a float tensor it comes from one min/max pass
    (NaN propagates into both, and an infinity is one of them), without ``isfinite``'s bool
    tensor of x's size: 0.25 ms against 1.5-2.2 ms on the ``[B, A, K]`` estimates of a
    coupling-9 iteration, which are checked several times an iteration."""
    if x.dtype not in _MINMAX_DTYPES or x.numel() == 0:
        if allow_minus_inf:
            return ~(torch.isnan(x) | (x == torch.inf)).any()
        return torch.isfinite(x).all()
    if allow_minus_inf:
        return x.max() < torch.inf
    lo, hi = torch.aminmax(x)
    return (lo > -torch.inf) & (hi < torch.inf)


def all_finite(x: torch.Tensor) -> bool:
    """``bool(torch.isfinite(x).all())`` through :func:`finite_flag`."""
    return bool(finite_flag(x))
