"""Pictures of worlds: each POI drawn with its radius, star and label in a small world; a world of
many POIs as collections (one artist for the radii, one for the stars, no labels)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from egr_gp.domain.plotting import MAX_DRAWN_ONE_BY_ONE, draw_world  # noqa: E402


def _world(p: int):
    g = torch.Generator().manual_seed(p)
    return (
        torch.rand(p, 2, generator=g) * 30,
        torch.rand(p, generator=g) + 0.5,
        torch.full((p,), 2.0),
        torch.full((p,), 3),
    )


def test_a_small_world_draws_each_poi_with_its_label():
    fig, ax = plt.subplots()
    draw_world(ax, *_world(5), torch.rand(4, 3, 2) * 30)
    assert len(ax.patches) == 5 and len(ax.texts) == 5
    plt.close(fig)


def test_a_world_of_many_pois_is_drawn_as_collections():
    p = MAX_DRAWN_ONE_BY_ONE + 50
    fig, ax = plt.subplots()
    draw_world(ax, *_world(p), torch.rand(4, 3, 2) * 30)
    assert len(ax.patches) == 0 and len(ax.texts) == 0
    radii, stars = ax.collections
    assert len(radii.get_paths()) == p and len(stars.get_offsets()) == p
    plt.close(fig)
