"""Rover sensors (paper eqs. 5, 6): POI and rover densities in four quadrants around each rover.

Each rover reads 8 values, ``[poi_q0 .. poi_q3, rover_q0 .. rover_q3]``:
for the POIs in quadrant ``q``, ``sum_k V_k / d(i, k)``; for the other rovers in quadrant ``q``,
``sum_j 1 / d(i, j)``. Distances are clamped below at ``min_dist``. ``density="inverse_sq"`` uses
``1/d^2`` as the lab's codebases do. An empty quadrant reads 0.

Quadrant rule (exactly one quadrant per target): the bearing ``theta`` of a target, measured
counter-clockwise from the +x axis (``frame="world"``) or from the rover's heading
(``frame="heading"``), is taken in ``[0, 360)`` degrees, and quadrant ``q`` is the half-open
interval ``[90 q, 90 (q + 1))``. So a target due east belongs to quadrant 0, due north to 1, due
west to 2, due south to 3, and a target at the rover's own position (``theta = 0`` by convention)
to quadrant 0. The rule is evaluated with sign tests, not ``atan2``, so it is exact on the axes.

Shapes: ``...`` batch dimensions, N rovers, P POIs; targets are the P POIs then the N rovers.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from egr_gp.domain import checks

DENSITIES = ("inverse", "inverse_sq")
FRAMES = ("world", "heading")
N_SENSORS = 8


def rover_sensors(
    positions: Any,
    pois: Any,
    values: Any,
    *,
    min_dist: float = 1.0,
    density: str = "inverse",
    heading: Any | None = None,
) -> Tensor:
    """The 8 sensor values of every rover.

    Args:
        positions: ``[..., N, 2]`` rover positions.
        pois: ``[..., P, 2]`` POI positions.
        values: POI values, a scalar or ``[..., P]``, >= 0.
        min_dist: lower clamp of each distance, > 0.
        density: ``"inverse"`` (``1/d``, the paper) or ``"inverse_sq"`` (``1/d^2``).
        heading: None for world-aligned quadrants, or ``[..., N]`` headings in radians
            (counter-clockwise from +x) for the rover-heading frame.

    Returns:
        ``[..., N, 8]``: POI densities in quadrants 0-3, then rover densities in quadrants 0-3.
    """
    pos = checks.as_points(positions, "positions")
    p = checks.as_points(pois, "pois", pos.dtype)
    vals = checks.as_per_poi(values, "values", p.shape[-2], pos.dtype, minimum=0.0)
    checks.check_positive(min_dist, "min_dist")
    check_density(density)
    if heading is not None:
        heading = checks.to_tensor(heading, "heading").to(pos.dtype)
        if heading.shape[-1:] != pos.shape[-2:-1]:
            raise ValueError(f"heading must have shape [..., N], got {tuple(heading.shape)}")
        if not bool(torch.isfinite(heading).all()):
            raise ValueError("heading must be finite (no NaN or inf)")
    batch = checks.broadcast_batch(
        {"positions": pos.shape[:-2], "pois": p.shape[:-2], "values": vals.shape[:-1]}
    )
    n_rovers, n_pois = pos.shape[-2], p.shape[-2]
    pos = pos.expand(*batch, n_rovers, 2)
    targets = torch.cat([p.expand(*batch, n_pois, 2), pos], dim=-2)
    weights = target_weights(vals.expand(*batch, n_pois), n_rovers)
    offsets = channel_offsets(n_pois, n_rovers, pos.device)
    obs, _ = sense(pos, targets, weights, offsets, min_dist, density, heading)
    return obs


def check_density(density: str) -> str:
    if density not in DENSITIES:
        raise ValueError(f"density must be one of {DENSITIES}, got {density!r}")
    return density


def target_weights(values: Tensor, n_rovers: int) -> Tensor:
    """Sensor weight of each target as seen by each rover: ``V_k`` for POIs, 1 for other rovers.

    Args:
        values: ``[..., P]``.

    Returns:
        ``[..., N, P + N]``, with 0 where a rover would see itself.
    """
    batch, n_pois = values.shape[:-1], values.shape[-1]
    others = 1.0 - torch.eye(n_rovers, dtype=values.dtype, device=values.device)
    return torch.cat(
        [
            values.unsqueeze(-2).expand(*batch, n_rovers, n_pois),
            others.expand(*batch, n_rovers, n_rovers),
        ],
        dim=-1,
    )


# Quadrant lookup. With sx = sign(dx), sy = sign(dy) in {-1, 0, 1}, code = 3 sx + sy + 4 in 0..8
# indexes the quadrant of the half-open rule: e.g. code 5 = (0, +1) due north -> 1, code 3 =
# (0, -1) due south -> 3, code 4 = the rover's own position -> 0. Entries 9..17 repeat it + 4 for
# rover targets, so one lookup gives the sensor channel.
_QUADRANT_OF_CODE = [2, 2, 1, 3, 0, 1, 3, 0, 0]
QUADRANT_LUT = torch.tensor(
    _QUADRANT_OF_CODE + [q + 4 for q in _QUADRANT_OF_CODE], dtype=torch.long
)


SIGN_WEIGHTS = torch.tensor([3.0, 1.0])  # code = 3 sign(dx) + sign(dy) + offset
# up to this many position entries (B N 2) the sensors use the op-lean layout (measured: B = 1
# is bound by the number of tensor ops, B = 64 and up by memory)
SMALL_STEP = 256


def channel_offsets(n_pois: int, n_rovers: int, device: torch.device | str) -> Tensor:
    """``[P + N]`` float code offsets: 4 for POIs, 13 for rovers (see QUADRANT_LUT)."""
    return torch.cat(
        [torch.full((n_pois,), 4.0, device=device), torch.full((n_rovers,), 13.0, device=device)]
    )


def quadrant(dx: Tensor, dy: Tensor) -> Tensor:
    """Quadrant index 0-3 of the bearing of ``(dx, dy)`` by the half-open rule of this module.

    Args:
        dx, dy: ``[...]`` target offsets in the sensing frame.

    Returns:
        ``[...]`` long.
    """
    code = (3 * torch.sign(dx) + torch.sign(dy) + 4).long()
    return QUADRANT_LUT.to(code.device)[code]


class SenseBuffers:
    """Work tensors ``[B, N, P + N]`` reused by :func:`sense` from step to step.

    With many worlds the sensors are memory-bound, and writing into tensors that already exist
    halves their cost (measured: 1.4 vs 3.3 ms at B = 1024) compared with allocating fresh ones.
    ``sense`` returns ``dist`` as one of these buffers: it is overwritten by the next call.
    """

    def __init__(self, shape: torch.Size, dtype: torch.dtype, device: torch.device) -> None:
        self.dx, self.dy, self.dist, self.dens = (
            torch.empty(shape, dtype=dtype, device=device) for _ in range(4)
        )
        self.index = torch.empty(shape, dtype=torch.long, device=device)
        self.lut = QUADRANT_LUT.to(device).expand(*shape[:-1], QUADRANT_LUT.shape[0])


def sense(
    positions: Tensor,
    targets: Tensor,
    weights: Tensor,
    offsets: Tensor,
    min_dist: float,
    density: str,
    heading: Tensor | None = None,
    *,
    lut: Tensor | None = None,
    sign_weights: Tensor | None = None,
    buffers: SenseBuffers | None = None,
) -> tuple[Tensor, Tensor]:
    """Sensor kernel without argument checks (the environment's hot path).

    Args:
        positions: ``[..., N, 2]``.
        targets: ``[..., P + N, 2]``; POIs first, then rovers.
        weights: ``[..., N, P + N]`` from :func:`target_weights`.
        offsets: ``[P + N]`` from :func:`channel_offsets`.
        heading: None or ``[..., N]`` radians.
        lut: :data:`QUADRANT_LUT` already on the right device (saves a copy per call).
        sign_weights: :data:`SIGN_WEIGHTS` in the positions' dtype and device: given, the
            op-lean layout for few worlds is used; None chooses by size.
        buffers: :class:`SenseBuffers` of the right shape: the layout for many worlds writes
            into them (``dist`` is then one of them).

    Returns:
        ``(obs [..., N, 8], dist [..., N, P + N])``; the raw distances are returned so that callers
        (the environment's G) need not recompute them.
    """
    if sign_weights is None and buffers is None and positions.numel() <= SMALL_STEP:
        sign_weights = SIGN_WEIGHTS.to(positions)
    lut = QUADRANT_LUT.to(positions.device) if lut is None else lut
    if sign_weights is not None and heading is None:
        # few worlds: the step is bound by the number of tensor ops, so one [..., N, P + N, 2]
        # difference gives the norm (hypot: one op) and the sign code (one matmul)
        diff = targets.unsqueeze(-3) - positions.unsqueeze(-2)
        dist = torch.hypot(diff[..., 0], diff[..., 1])
        code = torch.sign(diff) @ sign_weights + offsets  # 3 sign(dx) + sign(dy) + offset
        channel = torch.take(lut, code.long())
        dens = dist.clamp(min=min_dist)
    else:
        # many worlds: memory-bound, so contiguous x and y planes, work tensors written in
        # place, sqrt of a fused multiply-add (twice as fast as hypot here) and a gather from the
        # broadcast table (faster than take)
        shape = (*positions.shape[:-1], targets.shape[-2])
        buf = buffers or SenseBuffers(torch.Size(shape), positions.dtype, positions.device)
        tx = targets[..., 0].contiguous().unsqueeze(-2)
        ty = targets[..., 1].contiguous().unsqueeze(-2)
        dx = torch.sub(tx, positions[..., 0].unsqueeze(-1), out=buf.dx)
        dy = torch.sub(ty, positions[..., 1].unsqueeze(-1), out=buf.dy)
        dist = torch.mul(dx, dx, out=buf.dist).addcmul_(dy, dy).sqrt_()
        if heading is not None:
            cos, sin = torch.cos(heading).unsqueeze(-1), torch.sin(heading).unsqueeze(-1)
            dx, dy = dx * cos + dy * sin, dy * cos - dx * sin
        # dx, dy are not needed past here: their signs overwrite them, 3 sign(dx) + sign(dy)
        code = dy.sign_().add_(offsets).add_(dx.sign_(), alpha=3)
        channel = torch.gather(buf.lut, -1, buf.index.copy_(code))
        dens = torch.clamp(dist, min=min_dist, out=buf.dens)
    if density == "inverse":
        dens = torch.div(weights, dens, out=dens)
    else:
        dens = torch.div(weights, dens.square_(), out=dens)
    obs = torch.zeros(*dens.shape[:-1], N_SENSORS, dtype=dens.dtype, device=dens.device)
    return obs.scatter_add_(-1, channel, dens), dist
