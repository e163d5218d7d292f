"""The preview rasteriser: pixel centres inside each triangle, the nearest triangle on top, as matplotlib draws."""

from __future__ import annotations

import numpy as np
import pytest

from facedrive.export.raster import preview_images, rasterise

RED, BLUE = np.array([255, 0, 0], np.uint8), np.array([0, 0, 255], np.uint8)


def _inside(polygon, width, height):
    """Pixels whose centre is strictly inside a triangle (a brute-force reference)."""
    j, i = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    p = np.stack([j, i], axis=-1)
    signs = []
    for k in range(3):
        a, b = polygon[k], polygon[(k + 1) % 3]
        signs.append((b[0] - a[0]) * (p[..., 1] - a[1]) - (b[1] - a[1]) * (p[..., 0] - a[0]))
    signs = np.stack(signs)
    return (signs > 0).all(axis=0) | (signs < 0).all(axis=0)


@pytest.mark.parametrize("seed", range(8))
def test_a_triangle_covers_the_pixel_centres_inside_it(seed):
    rng = np.random.default_rng(seed)
    polygon = rng.uniform(-5, 45, (3, 2))  # partly outside the image too
    image = rasterise(polygon[None], RED[None], (40, 30))
    covered = (image == RED).all(axis=2)
    inside = _inside(polygon, 40, 30)
    assert (covered | ~inside).all()  # every centre strictly inside is drawn
    # anything else drawn lies on the outline: within a pixel of a strictly-inside centre or an edge
    assert (covered & ~inside).sum() <= 2 * 40


def test_triangles_sharing_edges_leave_no_seam_and_no_overlap():
    # a fan of triangles around a point: every pixel centre of the hexagon-ish region drawn exactly once
    angles = np.linspace(0, 2 * np.pi, 9)[:-1]
    ring = np.stack([20 + 15 * np.cos(angles), 15 + 12 * np.sin(angles)], axis=1)
    polygons = np.stack([np.stack([[20.3, 15.2], ring[k], ring[(k + 1) % 8]]) for k in range(8)])
    counts = np.zeros((30, 40), int)
    for polygon in polygons:
        counts += (rasterise(polygon[None], RED[None], (40, 30)) == RED).all(axis=2)
    assert counts.max() == 1
    whole = (rasterise(ring[[0, 2, 4]][None], RED[None], (40, 30)) == RED).all(axis=2)  # inside the fan
    assert (counts[whole] == 1).all()


def test_the_later_triangle_is_in_front():
    square = np.array([[0, 0], [30, 0], [30, 30]], float), np.array([[0, 0], [30, 30], [0, 30]], float)
    big = np.array([[-10, -10], [80, -10], [-10, 80]], float)
    image = rasterise(np.stack([big, *square]), np.stack([BLUE, RED, RED]), (30, 30))
    assert (image == RED).all()
    image = rasterise(np.stack([*square, big]), np.stack([RED, RED, BLUE]), (30, 30))
    assert (image == BLUE).all()


def test_previews_look_like_the_matplotlib_still(grid):
    from facedrive.export import render_mesh
    from facedrive.export.render import _camera, _limits

    size = (120, 100)
    ours = next(preview_images(grid.vertices[None], grid.triangles(), "three-quarter", size))
    # the same framing drawn by matplotlib into a figure of the same pixels
    limits = _limits([(grid.vertices @ _camera("three-quarter").T)[:, :2]], margin=0.08)
    from facedrive.export.render import new_figure

    figure = new_figure(size[0] / 100, size[1] / 100, 100)
    render_mesh(grid.vertices, grid.faces, view="three-quarter", ax=figure.add_axes((0, 0, 1, 1)), limits=limits)
    figure.canvas.draw()
    theirs = np.asarray(figure.canvas.buffer_rgba())[: size[1], : size[0], :3]
    background = (ours == 255).all(axis=2), (theirs == 255).all(axis=2)
    assert (background[0] == background[1]).mean() > 0.97  # the same silhouette, up to edge pixels
    both = ~background[0] & ~background[1]
    assert np.median(np.abs(ours[both].astype(int) - theirs[both])) <= 2  # the same shading
