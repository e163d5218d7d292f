"""A vectorised scan-line rasteriser for animated previews: numpy only, one frame at a time.

Matplotlib draws a preview frame through Python objects (one ``PolyCollection`` a frame,
about 70 ms at 11k vertices); a take of 1,500 frames then takes minutes. Here the same
picture (the same projection, back-face culling, painter's order and flat Lambert shading as
:mod:`facedrive.export.render`, from its ``_scene`` and ``_facecolors``) is scan-converted
with array operations:

1. every visible triangle's pixel rows are the rows whose centres lie in ``[y_min, y_max)``;
2. on each such row the triangle's two edges crossing the row centre (each edge half-open in
   y, so a row through a shared vertex meets each triangle's outline exactly twice) bound
   the span of pixel centres it covers;
3. each covered pixel takes the largest painter's rank drawn on it (``np.maximum.at``),
   which is the nearest triangle in the order the scene sorted them: a painter's algorithm
   whose result does not depend on the order numpy writes repeated indices in.

A pixel belongs to a triangle exactly when its centre lies inside it (top-left style
half-open edges): the same convention as any GPU rasteriser, so neighbouring triangles
neither overlap nor leave seams.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from .render import _SKIN, _camera, _facecolors, _limits, _scene

__all__ = ["rasterise", "preview_images"]

_BACKGROUND = (255, 255, 255)


def rasterise(polygons: np.ndarray, colours: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Flat triangles in pixel coordinates, later ones in front, as an RGB image.

    Parameters
    ----------
    polygons : (T, 3, 2) float array
        Corners in pixels: x to the right, y downwards, pixel (i, j) centred at (j + 0.5, i + 0.5).
    colours : (T, 3) uint8 array
    size : (width, height)

    Returns
    -------
    (height, width, 3) uint8 array
        White where no triangle covers a pixel centre.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.export.raster import rasterise
    >>> square = np.array([[[0, 0], [4, 0], [4, 4]], [[0, 0], [4, 4], [0, 4]]], dtype=float)
    >>> image = rasterise(square, np.array([[255, 0, 0], [0, 0, 255]], np.uint8), (6, 5))
    >>> red = (image == [255, 0, 0]).all(axis=2)
    >>> blue = (image == [0, 0, 255]).all(axis=2)
    >>> int(red.sum()), int(blue.sum()), bool((red | blue).sum() == 16)  # the square's 16 pixels, each once
    (10, 6, True)
    """
    width, height = (int(s) for s in size)
    polygons = np.asarray(polygons, dtype=np.float64)
    # corners sorted by y (top, middle, bottom), as 1-D arrays: numpy combines columns far faster than it
    # reduces along a length-3 axis
    xs = [polygons[:, k, 0] for k in range(3)]
    ys = [polygons[:, k, 1] for k in range(3)]
    for i, j in ((0, 1), (1, 2), (0, 1)):  # a sorting network: three compare-and-swaps of whole columns
        swap = ys[i] > ys[j]
        xs[i], xs[j] = np.where(swap, xs[j], xs[i]), np.where(swap, xs[i], xs[j])
        ys[i], ys[j] = np.where(swap, ys[j], ys[i]), np.where(swap, ys[i], ys[j])
    (x0, x1, x2), (y0, y1, y2) = xs, ys
    first_row = np.clip(np.ceil(y0 - 0.5), 0, height).astype(np.int64)
    end_row = np.clip(np.ceil(y2 - 0.5), 0, height).astype(np.int64)
    triangle, row = _expand(first_row, np.maximum(end_row - first_row, 0))  # one entry per (triangle, pixel row)
    centre = row + 0.5
    # every row centre in [y0, y2) meets the long edge (top to bottom) and one short edge: top to middle above
    # y1, middle to bottom from y1 on (each edge half-open in y); a horizontal edge meets no row centre, so the
    # infinite slope it gets is never chosen
    with np.errstate(divide="ignore", invalid="ignore"):
        long_slope, upper_slope, lower_slope = (x2 - x0) / (y2 - y0), (x1 - x0) / (y1 - y0), (x2 - x1) / (y2 - y1)
        along = x0[triangle] + (centre - y0[triangle]) * long_slope[triangle]
        upper = centre < y1[triangle]
        short = np.where(upper, x0[triangle] + (centre - y0[triangle]) * upper_slope[triangle],
                         x1[triangle] + (centre - y1[triangle]) * lower_slope[triangle])
    left, right = np.minimum(along, short), np.maximum(along, short)
    first_col = np.clip(np.ceil(left - 0.5), 0, width).astype(np.int64)
    end_col = np.clip(np.ceil(right - 0.5), 0, width).astype(np.int64)
    # one entry per covered pixel: a span's pixels are consecutive, so each is its span's first pixel (as a flat
    # image index) plus its place among all the entries minus the span's first entry; two repeats, no gathers
    count = np.maximum(end_col - first_col, 0)
    entries = np.cumsum(count) - count
    pixel = np.repeat(row * width + first_col - entries, count) + np.arange(int(count.sum()))
    rank = np.zeros(height * width, dtype=np.int32)  # 0: background; t + 1: triangle t
    np.maximum.at(rank, pixel, np.repeat((triangle + 1).astype(np.int32), count))
    # the palette as one 32-bit word per colour: a 1-D gather, viewed back as bytes
    palette = np.zeros((len(colours) + 1, 4), dtype=np.uint8)
    palette[0, :3] = _BACKGROUND
    palette[1:, :3] = colours
    return palette.view(np.uint32)[:, 0][rank].view(np.uint8).reshape(height, width, 4)[..., :3]


def _expand(start: np.ndarray, count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each i, ``count[i]`` entries ``(i, start[i] + 0 .. count[i] - 1)``, as two flat arrays."""
    owner = np.repeat(np.arange(len(count)), count)
    offsets = np.arange(len(owner)) - np.repeat(np.cumsum(count) - count, count)
    return owner, start[owner] + offsets


def preview_images(frames, triangles: np.ndarray, view, size: tuple[int, int], progress=None) -> Iterator[np.ndarray]:
    """RGB images (height, width, 3) uint8 of ``frames``, one shared framing, one at a time.

    Parameters
    ----------
    frames : (F, N, 3) float array
        Checked vertex positions (float32 or float64; read one frame at a time).
    triangles : (T, 3) int array
    view : str or (azimuth, elevation)
    size : (width, height)
    progress : callable, optional
        ``progress(label, done, total)`` about 50 times in all.

    Yields
    ------
    (height, width, 3) uint8 array

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.export.raster import preview_images
    >>> tri = np.array([[0, 1, 2]])
    >>> frames = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]] * 2)
    >>> [image.shape for image in preview_images(frames, tri, "front", (40, 30))]
    [(30, 40, 3), (30, 40, 3)]
    """
    width, height = (int(s) for s in size)
    camera = _camera(view)
    n = len(frames)
    (x0, x1), (y0, y1) = _limits([(np.asarray(f, np.float64) @ camera.T)[:, :2] for f in frames[:: max(1, n // 50)]],
                                 margin=0.08)
    # equal scale on both axes, the limits' box centred in the image (as matplotlib's equal aspect does)
    scale = min(width / (x1 - x0), height / (y1 - y0))
    shift = np.array([width / 2 - scale * (x0 + x1) / 2, height / 2 + scale * (y0 + y1) / 2])
    flip = np.array([scale, -scale])  # image rows run downwards
    step = max(1, n // 50)

    # one frame at a time; ffmpeg encodes in its own process meanwhile (drawing with two threads measured 1.2x
    # the CPU time and no faster on a shared 2-core machine: numpy's loops here are short)
    for i in range(n):
        scene = _scene(np.asarray(frames[i], dtype=np.float64), triangles, camera)
        colours = np.rint(255 * _facecolors(scene, triangles, None, None, None, _SKIN)[:, :3]).astype(np.uint8)
        yield rasterise(scene.polygons * flip + shift, colours, (width, height))
        if progress is not None and (i % step == 0 or i == n - 1):
            progress("preview: rendering", i + 1, n)
