"""Headless pictures of meshes: shaded renders, error heat maps, contact sheets.

Animated previews (GIF, MP4) are in :mod:`facedrive.export.preview`, drawn the same way.

No GPU and no display are needed. A mesh is projected orthographically onto the image
plane of a view, back faces are culled, the remaining triangles are sorted far to near
(painter's algorithm) and drawn as one matplotlib ``PolyCollection`` on an Agg canvas,
each flat-shaded with a Lambert term from a light fixed to the camera. For a closed or
gently curved surface such as a face this gives correct occlusion; it is several times
faster than ``mplot3d``, which sorts and draws through Python objects.

Views are named by where the camera sits around a Y-up model that faces +Z (the ICT-FaceKit
convention): ``"front"`` looks at the face, ``"left"`` at the subject's left cheek (+X),
``"right"`` at the right cheek, ``"side"`` is ``"left"``, ``"three-quarter"`` is halfway
between front and left, slightly from above; or pass ``(azimuth, elevation)`` in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError
from ..files import atomic_write
from ..mesh import as_mesh
from ._frames import _checked_frames

__all__ = ["VIEWS", "Picture", "render_mesh", "render_comparison", "contact_sheet", "new_figure"]

#: Named views: camera (azimuth about +Y from +Z, elevation), in degrees.
VIEWS: dict[str, tuple[float, float]] = {
    "front": (0.0, 0.0),
    "left": (90.0, 0.0),
    "right": (-90.0, 0.0),
    "side": (90.0, 0.0),
    "three-quarter": (35.0, 10.0),
    "top": (0.0, 60.0),
}

_IMAGE_SUFFIXES = (".png", ".pdf", ".svg")
_SKIN = (0.82, 0.71, 0.64)
# light fixed to the camera, a little above and left of the view axis (camera coordinates)
_LIGHT = np.array([-0.3, 0.4, 1.0]) / np.linalg.norm([-0.3, 0.4, 1.0])
_AMBIENT = 0.22


@dataclass(frozen=True)
class Picture:
    """What a figure function wrote.

    Attributes
    ----------
    path : Path
    width, height : int
        Size in pixels (raster formats) or points at the figure's dpi (vector formats).
    vmin, vmax : float or None
        The heat-map colour range, or None when the picture has no heat map.
    """

    path: Path
    width: int
    height: int
    vmin: float | None = None
    vmax: float | None = None


# ----------------------------------------------------------------------------- geometry


def _camera(view) -> np.ndarray:
    """Rows: image right, image up, towards the camera (a rotation matrix)."""
    if isinstance(view, str):
        if view not in VIEWS:
            raise FaceDriveError(f"view: unknown view '{view}'; use one of {', '.join(VIEWS)} or (azimuth, elevation)")
        azimuth, elevation = VIEWS[view]
    else:
        try:
            azimuth, elevation = (float(a) for a in view)
        except (TypeError, ValueError):
            raise FaceDriveError(
                f"view: expected a view name or (azimuth, elevation) in degrees, got {view!r}") from None
        if not -89.0 <= elevation <= 89.0:
            raise FaceDriveError(f"view: elevation must lie within -89..89 degrees, got {elevation}")
    a, e = np.deg2rad(azimuth), np.deg2rad(elevation)
    toward = np.array([np.sin(a) * np.cos(e), np.sin(e), np.cos(a) * np.cos(e)])
    right = np.cross([0.0, 1.0, 0.0], toward)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(toward, right), toward])


@dataclass(frozen=True)
class _Scene:
    """Projected, culled, depth-sorted triangles of one mesh in one view."""

    polygons: np.ndarray  # (T', 3, 2) image coordinates, far to near
    shade: np.ndarray  # (T',) Lambert term in [0, 1]
    order: np.ndarray  # (T',) indices into the triangle array


def _scene(vertices: np.ndarray, triangles: np.ndarray, camera: np.ndarray) -> _Scene:
    projected = vertices @ camera.T
    # one coordinate of one corner per 1-D array: numpy combines columns far faster than it reduces along a
    # length-3 axis (the cross product, norm and mean below would otherwise be such reductions)
    x, y, z = (np.ascontiguousarray(projected[:, k]) for k in range(3))
    a, b, c = (np.ascontiguousarray(triangles[:, k]) for k in range(3))
    ux, uy, uz = x[b] - x[a], y[b] - y[a], z[b] - z[a]
    vx, vy, vz = x[c] - x[a], y[c] - y[a], z[c] - z[a]
    normals = np.stack([uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx], axis=1)
    length = np.sqrt(normals[:, 0] ** 2 + normals[:, 1] ** 2 + normals[:, 2] ** 2)
    # back-face culling: counter-clockwise (outward) triangles face the camera
    visible = np.flatnonzero((normals[:, 2] > 0) & (length > 0))
    depth = z[a[visible]] + z[b[visible]] + z[c[visible]]  # three times the mean: the same order
    # numpy's default (SIMD) sort: 4-5x faster than the stable one on a face's 17k visible triangles, a
    # third of a preview frame's time; triangles of exactly equal depth sums may come in either order
    order = visible[np.argsort(depth)]
    shade = np.clip(normals[order] @ _LIGHT / length[order], 0.0, 1.0)
    corners = np.stack([triangles[order, k] for k in range(3)], axis=1)  # (T', 3) vertex indices
    polygons = np.stack([x[corners], y[corners]], axis=2)  # (T', 3, 2)
    return _Scene(polygons, shade, order)


def _limits(point_sets, margin: float = 0.04):
    low = np.min([p.min(axis=0) for p in point_sets], axis=0)
    high = np.max([p.max(axis=0) for p in point_sets], axis=0)
    pad = margin * float((high - low).max())
    return (low[0] - pad, high[0] + pad), (low[1] - pad, high[1] + pad)


def _facecolors(scene: _Scene, triangles, values, cmap, norm, color) -> np.ndarray:
    light = _AMBIENT + (1.0 - _AMBIENT) * scene.shade
    if values is None:
        rgb = np.asarray(color, dtype=np.float64)[None] * light[:, None]
    else:
        per_triangle = values[triangles[scene.order]].mean(axis=1)
        # milder shading on heat maps so that the colour still reads against the colour bar
        rgb = cmap(norm(per_triangle))[:, :3] * (0.65 + 0.35 * light)[:, None]
    return np.concatenate([np.clip(rgb, 0, 1), np.ones((len(rgb), 1))], axis=1)


def _colormap(cmap):
    import matplotlib

    try:
        return matplotlib.colormaps[cmap] if isinstance(cmap, str) else cmap
    except KeyError:
        raise FaceDriveError(f"cmap: unknown matplotlib colour map '{cmap}'") from None


def _checked_values(values, n: int, name: str = "values") -> np.ndarray:
    try:
        values = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise FaceDriveError(f"{name}: expected a numeric array of shape ({n},)") from None
    if values.shape != (n,):
        raise FaceDriveError(f"{name}: expected one value per vertex, shape ({n},), got {values.shape}")
    if not np.isfinite(values).all():
        raise FaceDriveError(f"{name}: holds NaN or infinite values")
    return values


def _range(value_sets, vmin, vmax) -> tuple[float, float]:
    low = float(min(v.min() for v in value_sets)) if vmin is None else float(vmin)
    high = float(max(v.max() for v in value_sets)) if vmax is None else float(vmax)
    if not (np.isfinite(low) and np.isfinite(high)):
        raise FaceDriveError(f"vmin/vmax: expected finite numbers, got {vmin!r}, {vmax!r}")
    if high < low:
        raise FaceDriveError(f"vmin/vmax: vmax {high:g} is below vmin {low:g}")
    if high == low:
        high = low + 1.0  # a constant field still needs a colour bar with some extent
    return low, high


def new_figure(width_in: float, height_in: float, dpi: float = 110.0):
    """A matplotlib Figure on an Agg canvas: no display and no pyplot state.

    The one figure factory of facedrive's pictures (renders, comparisons, previews and the
    experiments' plots).

    Parameters
    ----------
    width_in, height_in : float
        Size in inches.
    dpi : float

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from facedrive.export.render import new_figure
    >>> new_figure(2.0, 1.0, dpi=50).canvas.get_width_height()
    (100, 50)
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_in, height_in), dpi=dpi, facecolor="white")
    FigureCanvasAgg(figure)  # Agg: no display, no pyplot state
    return figure


def _draw(ax, scene: _Scene, facecolors: np.ndarray) -> None:
    from matplotlib.collections import PolyCollection

    # no antialiasing: antialiased fills leave hairline seams between triangles, and
    # stroking edges to hide them costs three times the fill; limits are set by the caller
    collection = PolyCollection(scene.polygons, facecolors=facecolors, edgecolors="none", antialiaseds=False)
    ax.add_collection(collection, autolim=False)


def _style(ax, limits) -> None:
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    ax.set_aspect("equal")
    ax.set_axis_off()


def _save(figure, path: Path) -> Picture:
    suffix = path.suffix.lower()
    atomic_write(path, lambda tmp: figure.savefig(tmp, format=suffix[1:], facecolor="white"))
    width, height = figure.canvas.get_width_height()
    return Picture(path, int(width), int(height))


def _checked_image_path(path) -> Path:
    path = Path(path)
    if path.suffix.lower() not in _IMAGE_SUFFIXES:
        raise FaceDriveError(f"{path}: a picture must end in {', '.join(_IMAGE_SUFFIXES)}")
    return path


def _animation(frames, faces):
    """The mesh of the first frame and the checked (F, N, 3) frames; (N, 3) is one frame.

    Floating-point frames are checked in place, not copied (a long take is hundreds of MB).
    """
    try:
        first = np.asarray(frames[0] if np.ndim(frames) == 3 and len(frames) else frames, dtype=np.float64)
    except (TypeError, ValueError):
        raise FaceDriveError("frames: not a numeric array") from None
    mesh = as_mesh(first, faces, name="frames")
    return mesh, _checked_frames(mesh, frames, keep_float=True)


# ----------------------------------------------------------------------------- public


def render_mesh(
    vertices,
    faces=None,
    *,
    values=None,
    view="front",
    cmap="YlOrRd",
    vmin: float | None = None,
    vmax: float | None = None,
    color=_SKIN,
    ax=None,
    colorbar: bool = False,
    colorbar_label: str = "",
    limits=None,
    dpi: float = 100.0,
):
    """Draw a flat-shaded mesh, or a per-vertex heat map on it, into matplotlib axes.

    Parameters
    ----------
    vertices : (N, 3) array or Mesh
        Vertex positions (a :class:`~facedrive.Mesh` brings its own faces).
    faces : (F, K) int array, optional
        Polygons padded with -1; required with a vertex array.
    values : (N,) array, optional
        Per-vertex scalar (e.g. error in mesh units) shown as a heat map; each triangle
        gets the mean of its corners.
    view : str or (azimuth, elevation)
        One of :data:`VIEWS` or angles in degrees.
    cmap : str or Colormap
        Heat-map colour map.
    vmin, vmax : float, optional
        Heat-map range; by default the range of ``values``.
    color : RGB triple
        Surface colour without ``values``.
    ax : matplotlib Axes, optional
        Where to draw; by default a new 4 x 4 inch figure on an Agg canvas.
    colorbar : bool
        Add a colour bar for the heat map beside ``ax``.
    colorbar_label : str
    limits : ((x0, x1), (y0, y1)), optional
        Image-plane extent; by default the projected mesh plus a small margin. Pass the
        same limits to panels that should line up.
    dpi : float
        Resolution of a new figure.

    Returns
    -------
    matplotlib Axes

    Raises
    ------
    FaceDriveError
        On a bad mesh, values of the wrong shape, an unknown view or colour map.

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.export import render_mesh
    >>> model = load_face_model()
    >>> ax = render_mesh(model.neutral, model.faces, view="three-quarter")
    >>> ax.figure.savefig("/tmp/face.png")  # doctest: +SKIP
    """
    mesh = as_mesh(vertices, faces, name="vertices")
    triangles = mesh.triangles()
    camera = _camera(view)
    scene = _scene(mesh.vertices, triangles, camera)
    norm = None
    if values is not None:
        from matplotlib.colors import Normalize

        values = _checked_values(values, mesh.n_vertices)
        norm = Normalize(*_range([values], vmin, vmax))
    cmap = _colormap(cmap)
    if ax is None:
        ax = new_figure(4.0, 4.0, dpi).add_axes((0.02, 0.02, 0.96, 0.96))
    _draw(ax, scene, _facecolors(scene, triangles, values, cmap, norm, color))
    _style(ax, limits if limits is not None else _limits([(mesh.vertices @ camera.T)[:, :2]]))
    if colorbar and norm is not None:
        box = ax.get_position()
        cax = ax.figure.add_axes((min(box.x1 + 0.01, 0.94), box.y0 + 0.1 * box.height, 0.03, 0.8 * box.height))
        _add_colorbar(ax.figure, cax, cmap, norm, colorbar_label)
    return ax


def _add_colorbar(figure, cax, cmap, norm, label):
    from matplotlib.cm import ScalarMappable

    bar = figure.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax)
    if label:
        bar.set_label(label)
    return bar


def render_comparison(
    path,
    meshes: dict,
    faces,
    errors: dict | None = None,
    views=("front", "side"),
    *,
    vmax: float | None = None,
    cmap: str = "YlOrRd",
    units: str = "mesh units",
    title: str | None = None,
    panel_inches: float = 2.6,
    dpi: float = 110.0,
) -> Picture:
    """A figure comparing shapes side by side, with per-vertex error heat maps.

    Columns follow the order of ``meshes`` (typically source | each method | truth); each
    view gives one row of shaded shapes and, when ``errors`` are given, one row of heat
    maps under the columns that have an error entry, all on one colour scale starting at 0
    with a colour bar in mesh units.

    Parameters
    ----------
    path : str or Path
        Output picture (``.png``, ``.pdf`` or ``.svg``); written atomically.
    meshes : dict label -> (N, 3) array
        The shapes, all on the same ``faces``.
    faces : (F, K) int array
    errors : dict label -> (N,) array or None, optional
        Per-vertex errors (distance to the truth) for some of the labels.
    views : sequence of view names or (azimuth, elevation)
    vmax : float, optional
        Top of the colour scale; by default the largest error shown.
    cmap : str
    units : str
        Unit of the colour bar label.
    title : str, optional
    panel_inches : float
        Size of one panel.
    dpi : float

    Returns
    -------
    Picture
        Path, pixel size and the colour range used.

    Raises
    ------
    FaceDriveError
        On an empty ``meshes``, shapes or errors of the wrong size, an error label absent
        from ``meshes``, or a bad suffix.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.export import render_comparison
    >>> model = load_face_model()
    >>> jaw = model.face(expression_weights={"jawOpen": 1.0})
    >>> picture = render_comparison("/tmp/cmp.png", {"source": model.neutral, "truth": jaw},
    ...                             model.faces, {"source": np.linalg.norm(jaw - model.neutral, axis=1)})
    >>> picture.vmin  # doctest: +SKIP
    0.0
    """
    path = _checked_image_path(path)
    if not meshes:
        raise FaceDriveError("meshes: expected at least one labelled shape")
    labels = list(meshes)
    shapes = {label: as_mesh(meshes[label], faces, name=f"meshes[{label!r}]") for label in labels}
    n = shapes[labels[0]].n_vertices
    for label, shape in shapes.items():
        if shape.n_vertices != n:
            raise FaceDriveError(f"meshes[{label!r}]: has {shape.n_vertices} vertices, the first shape {n}")
    errors = {} if errors is None else dict(errors)
    for label in errors:
        if label not in shapes:
            raise FaceDriveError(f"errors: label {label!r} is not one of the meshes ({', '.join(map(str, labels))})")
    error_values = {
        label: _checked_values(value, n, f"errors[{label!r}]") for label, value in errors.items() if value is not None
    }
    views = [views] if isinstance(views, str) else list(views)
    if not views:
        raise FaceDriveError("views: expected at least one view")
    cameras = [_camera(v) for v in views]
    triangles = shapes[labels[0]].triangles()
    colour_map = _colormap(cmap)
    norm = low = high = None
    if error_values:
        from matplotlib.colors import Normalize

        low, high = _range(list(error_values.values()), 0.0, vmax)
        norm = Normalize(low, high)

    rows_per_view = 2 if error_values else 1
    n_rows, n_cols = rows_per_view * len(views), len(labels)
    bar_width = 0.08 if norm else 0.0
    label_inches = 0.75 if norm else 0.0  # room for the colour bar's ticks and label
    width_inches = panel_inches * (n_cols + bar_width) + label_inches + 0.1
    figure = new_figure(width_inches, panel_inches * n_rows + (0.5 if title else 0.3), dpi)
    ratios = [1.0] * n_cols + ([bar_width] if norm else [])
    grid = figure.add_gridspec(
        n_rows, len(ratios), width_ratios=ratios, wspace=0.02, hspace=0.08,
        left=0.01, right=1.0 - (label_inches + 0.05) / width_inches, top=0.92 if title else 0.95, bottom=0.01,
    )
    for v, camera in enumerate(cameras):
        scenes = {label: _scene(shapes[label].vertices, triangles, camera) for label in labels}
        limits = _limits([(shapes[label].vertices @ camera.T)[:, :2] for label in labels])
        for c, label in enumerate(labels):
            ax = figure.add_subplot(grid[rows_per_view * v, c])
            _draw(ax, scenes[label], _facecolors(scenes[label], triangles, None, colour_map, None, _SKIN))
            _style(ax, limits)
            if v == 0:
                ax.set_title(str(label), fontsize=10)
            if not error_values:
                continue
            ax = figure.add_subplot(grid[rows_per_view * v + 1, c])
            _style(ax, limits)
            if label in error_values:
                colours = _facecolors(scenes[label], triangles, error_values[label], colour_map, norm, _SKIN)
                _draw(ax, scenes[label], colours)
                ax.set_title(f"error, max {error_values[label].max():.3g}", fontsize=8)
        if norm is not None:
            # the bar gets its own slot, so the heat-map panels keep the size of the shapes above
            slot = grid[rows_per_view * v + 1, n_cols].subgridspec(3, 1, height_ratios=[0.12, 0.76, 0.12])
            _add_colorbar(figure, figure.add_subplot(slot[1]), colour_map, norm, f"per-vertex error ({units})")
    if title:
        figure.suptitle(title, fontsize=12)
    picture = _save(figure, path)
    return Picture(picture.path, picture.width, picture.height, low, high)


def _frame_indices(n_frames: int, n: int) -> np.ndarray:
    return np.unique(np.round(np.linspace(0, n_frames - 1, min(n, n_frames))).astype(np.int64))


def contact_sheet(
    path,
    frames,
    faces,
    n: int = 12,
    *,
    view="front",
    columns: int | None = None,
    frame_rate: float | None = None,
    panel_inches: float = 2.0,
    dpi: float = 110.0,
) -> Picture:
    """A grid of ``n`` evenly spaced frames of an animation.

    Parameters
    ----------
    path : str or Path
        Output picture (``.png``, ``.pdf`` or ``.svg``); written atomically.
    frames : (F, N, 3) array
    faces : (F', K) int array
    n : int
        Frames to show (all of them when the animation is shorter).
    view : str or (azimuth, elevation)
    columns : int, optional
        Grid columns; by default about the square root of ``n``, at most 6.
    frame_rate : float, optional
        When given, panels are captioned with times in seconds instead of frame numbers.
    panel_inches, dpi : float

    Returns
    -------
    Picture

    Raises
    ------
    FaceDriveError
        On frames of the wrong shape, ``n < 1`` or a bad suffix.

    Examples
    --------
    >>> from facedrive.export import contact_sheet
    >>> contact_sheet("/tmp/sheet.png", frames, model.faces, n=8)  # doctest: +SKIP
    """
    path = _checked_image_path(path)
    if int(n) != n or n < 1:
        raise FaceDriveError(f"n: expected a number of frames >= 1, got {n!r}")
    mesh, frames = _animation(frames, faces)
    picked = _frame_indices(len(frames), int(n))
    cols = int(columns) if columns else min(6, int(np.ceil(np.sqrt(len(picked)))))
    if cols < 1:
        raise FaceDriveError(f"columns: expected at least 1, got {columns!r}")
    rows = int(np.ceil(len(picked) / cols))
    camera = _camera(view)
    triangles = mesh.triangles()
    limits = _limits([(frames[i] @ camera.T)[:, :2] for i in picked])
    figure = new_figure(panel_inches * cols, panel_inches * rows * 1.08, dpi)
    grid = figure.add_gridspec(rows, cols, wspace=0.02, hspace=0.1, left=0.01, right=0.99, top=0.96, bottom=0.01)
    for slot, index in enumerate(picked):
        ax = figure.add_subplot(grid[slot // cols, slot % cols])
        scene = _scene(frames[index], triangles, camera)
        _draw(ax, scene, _facecolors(scene, triangles, None, None, None, _SKIN))
        _style(ax, limits)
        caption = f"t = {index / frame_rate:.2f} s" if frame_rate else f"frame {index}"
        ax.set_title(caption, fontsize=8)
    return _save(figure, path)
