"""Slow, obviously correct reference implementations (plain Python loops) to test against."""

from __future__ import annotations

import math


def poi_score(rovers, poi, value, radius, coupling, min_dist=1.0, score="mean_closest"):
    """Score of one POI at one joint state; ``rovers`` a list of (x, y)."""
    ds = sorted(math.dist(r, poi) for r in rovers)
    if coupling > len(ds):
        return 0.0
    closest = ds[:coupling]
    if not all(d < radius for d in closest):
        return 0.0
    if score == "mean_closest":
        return value / (sum(max(d, min_dist) for d in closest) / coupling)
    return value / max(min_dist**2, closest[0] ** 2)


def system_reward(rovers, pois, values, radii, couplings, **kw):
    return sum(
        poi_score(rovers, p, v, r, c, **kw)
        for p, v, r, c in zip(pois, values, radii, couplings, strict=True)
    )


def episode_reward(trajectory, pois, values, radii, couplings, include_start=False, **kw):
    """``trajectory`` a list over time of lists of (x, y)."""
    steps = trajectory if include_start else trajectory[1:]
    total = 0.0
    for p, v, r, c in zip(pois, values, radii, couplings, strict=True):
        total += max(poi_score(state, p, v, r, c, **kw) for state in steps)
    return total


def difference_reward(trajectory, i, *args, **kw):
    without = [[pos for j, pos in enumerate(state) if j != i] for state in trajectory]
    return episode_reward(trajectory, *args, **kw) - episode_reward(without, *args, **kw)


def dpp_reward(trajectory, i, n, *args, **kw):
    with_copies = [list(state) + [state[i]] * n for state in trajectory]
    return (episode_reward(with_copies, *args, **kw) - episode_reward(trajectory, *args, **kw)) / n


def sensors(rovers, pois, values, min_dist=1.0, density="inverse", heading=None):
    """8 sensor values per rover, quadrants by angle from atan2 in degrees (an independent rule)."""
    out = []
    for i, (x, y) in enumerate(rovers):
        row = [0.0] * 8
        h = 0.0 if heading is None else heading[i]
        targets = [(p, v, 0) for p, v in zip(pois, values, strict=True)]
        targets += [(r, 1.0, 4) for j, r in enumerate(rovers) if j != i]
        for (tx, ty), w, offset in targets:
            dx, dy = tx - x, ty - y
            d = max(math.hypot(dx, dy), min_dist)
            angle = 0.0 if dx == 0 and dy == 0 else math.degrees(math.atan2(dy, dx) - h) % 360.0
            q = min(int(angle // 90.0), 3)
            row[offset + q] += w / (d if density == "inverse" else d * d)
        out.append(row)
    return out
