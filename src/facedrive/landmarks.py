"""Six facial landmarks found on any neutral head from its geometry alone, and on a take's markers.

The landmarks a registration starts from (:func:`facedrive.register.register_markers`):
``nose_tip``, ``chin``, ``mouth_left``, ``mouth_right``, ``eye_outer_left`` and
``eye_outer_right``, where *left* is the subject's left. Nothing here knows a particular
mesh: no vertex numbers, no units, no up axis. Every length is a fraction of the head's
own size ``s`` (the RMS distance of its surface from its centroid, area-weighted).

The steps of :func:`find_landmarks`:

1. **Symmetry plane.** Area-weighted surface samples; the principal axis of their
   covariance whose mirror fits best starts it (a mirror-symmetric shape has its plane's
   normal among them), and the plane's tilt and offset are then fitted by Nelder-Mead to
   the trimmed mean squared distance of the mirrored samples from the surface.
2. **Facing.** The nose is the vertex near the plane that protrudes most along its normal
   above the mean of the surface within ``0.35 s``; its normal, in the plane, is a first
   facing direction.
3. **Openings.** An orthographic depth image of the head seen from the facing direction.
   Its black top-hat (grey closing minus depth, ``scipy.ndimage``) is large where the
   surface dips into something narrower than the closing disc: the holes of the eyes and
   mouth (through a hole one sees the inside of the back of the head), their pockets, or
   their creases where the mesh is closed. Thresholded from deep to shallow: the eyes are
   the first mirror pair of blobs well off the plane; the mouth the first blob on the
   plane, wider than tall, on the other side of the nose. That also tells up from down.
4. **Refined frame.** Up is the eyes' midpoint minus the mouth's (within the plane),
   forward is perpendicular to it, left is ``up x forward``; step 3 is repeated in it
   (and the first view kept where the openings do not all show in the second).
5. **Landmarks.** The corners are the lateral extremes of the blobs, the shorter side's
   replaced by the mirror image of the longer side's (a crease fades before its corner,
   often more on one side), put on the vertex nearest in 3-d to the skin there (the closed
   depth image: a hole's rim, not what shows through it). Where the mesh has boundary
   loops rimming the openings (at the skin, not a mouth bag's inner loop deep inside), the
   outer eye corners are the eye rims' lateral extreme vertices and each mouth corner
   reaches at least as far as the mouth's rim. The nose tip is the most forward surface
   point on the symmetry plane around the nose; the chin is the most
   ``forward - up`` point of the symmetry line below the mouth (where the front of the
   chin turns under), looked for no farther below the mouth than the eyes are above it.

Each landmark has a confidence in 0..1 from the evidence behind it (symmetry residual,
how deep its opening is, how equal the two sides' corners came out, how fine the mesh is
around it: its vertex is only good to about half an edge);
:attr:`Landmarks.warnings` names those under :data:`LOW_CONFIDENCE`.

:func:`find_landmark_markers` finds the nose tip, chin, mouth corners and (from the take's
motion) the outer eye corners among a take's markers from the neutral cloud's symmetry,
shape and motion.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .errors import FaceDriveError
from .mesh import as_mesh

__all__ = ["LANDMARK_NAMES", "LOW_CONFIDENCE", "Landmarks", "MarkerLandmarks", "find_landmarks",
           "find_landmark_markers", "head_frame"]

#: The six landmarks, in this order everywhere (files, tables, registration).
LANDMARK_NAMES = ("nose_tip", "chin", "mouth_left", "mouth_right", "eye_outer_left", "eye_outer_right")

#: A landmark below this confidence is named in :attr:`Landmarks.warnings`.
LOW_CONFIDENCE = 0.5

_PIXELS_PER_SIZE = 150  # depth-image cells per head size s: a cell is under 1 mm on an adult head
_CLOSING_RADIUS = 0.05  # of s: wider than the lips' crease or an eye opening is tall, narrower than the nose
_NOSE_RADIUS = 0.35  # of s: the neighbourhood the nose stands out of
_PLANE_BAND = 0.03  # of s: "on the symmetry plane"
_NOSE_CANDIDATES = 3  # protrusions tried as the nose
# the mesh's resolution at a landmark (mean edge length at its vertex, of s): the target of 1 cm on an
# adult head (s about 12 cm) is about an edge where edges are 0.1 s long, so confidence falls to 0 there
_FINE_EDGE, _COARSE_EDGE = 0.05, 0.12
# outer eye corners' distance apart over the mouth corners': 1.65-2.01 on ten ICT identities (median 1.76),
# 1.79 on the MakeHuman head (from benchmarks/data/landmarks_*.json)
_EYE_TO_MOUTH_WIDTH = 1.75
_THRESHOLDS = (0.2, 0.1, 0.06, 0.04, 0.025, 0.016, 0.010, 0.006, 0.004)  # top-hat depth levels, of s


@dataclass(frozen=True)
class Landmarks:
    """The six landmarks of a head and how sure each one is.

    Attributes
    ----------
    vertices : dict of str -> int
        Landmark name (:data:`LANDMARK_NAMES`) -> vertex index.
    positions : (6, 3) float64
        The landmark vertices' positions, in :data:`LANDMARK_NAMES` order.
    confidence : dict of str -> float
        0..1 per landmark.
    frame : (3, 3) float64
        Rows: the subject's left, up and forward, unit vectors in the mesh's coordinates.
    size : float
        The head size ``s`` every threshold is a fraction of, mesh units.
    symmetry_residual : float
        Median distance of the mirrored surface from the surface, as a fraction of ``size``.
    opening_depth : float
        Top-hat level (fraction of ``size``) at which the shallower of the eyes and mouth
        was found: 0.1 or more for holes and pockets, 0.004-0.03 for closed creases.
    warnings : list of str
    """

    vertices: dict
    positions: np.ndarray
    confidence: dict
    frame: np.ndarray
    size: float
    symmetry_residual: float
    opening_depth: float
    warnings: list = field(default_factory=list)

    def as_dict(self) -> dict:
        """``{name: vertex}`` in :data:`LANDMARK_NAMES` order (what ``facedrive landmarks`` writes)."""
        return {name: int(self.vertices[name]) for name in LANDMARK_NAMES}

    def report(self) -> str:
        """One line per landmark (vertex, confidence), then the frame and any warnings."""
        lines = [f"{name:>16s}  vertex {self.vertices[name]:>7d}  confidence {self.confidence[name]:.2f}"
                 for name in LANDMARK_NAMES]
        up = int(np.argmax(np.abs(self.frame[1])))
        kind = "holes or pockets" if self.opening_depth >= 0.04 else "creases"
        lines.append(f"head size {self.size:.3g} (mesh units), up is {'-' if self.frame[1, up] < 0 else '+'}"
                     f"{'XYZ'[up]}, symmetry residual {100 * self.symmetry_residual:.2f}% of it, openings found "
                     f"at depth {100 * self.opening_depth:.1f}% ({kind})")
        lines.extend(f"warning: {w}" for w in self.warnings)
        return "\n".join(lines)


# ----------------------------------------------------------------------------- sampling and symmetry


def _surface_samples(vertices, triangles, count, rng):
    """Area-weighted random points on the surface: (n, 3) points and their triangles."""
    p = vertices[triangles]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    if not area.sum() > 0:
        raise FaceDriveError("mesh: its triangles have no area")
    tri = rng.choice(len(triangles), size=count, p=area / area.sum())
    a, b = rng.random(count), rng.random(count)
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    q = p[tri]
    return q[:, 0] + a[:, None] * (q[:, 1] - q[:, 0]) + b[:, None] * (q[:, 2] - q[:, 0]), tri


def _mirror(points, normal, offset):
    return points - 2.0 * (points @ normal - offset)[:, None] * normal


def _refine_plane(cost, points, size):
    """Nelder-Mead on a plane's tilt and offset, from the principal axis of ``points`` with the lowest ``cost``."""
    from scipy.optimize import minimize

    centroid = points.mean(axis=0)
    _, axes = np.linalg.eigh(np.cov((points - centroid).T))
    start = min(axes.T, key=lambda axis: cost(axis, float(axis @ centroid)))
    tangent = np.linalg.svd(start[None])[2][1:]  # two unit vectors across the start normal

    def plane(params):
        normal = start + params[:2] @ tangent
        normal /= np.linalg.norm(normal)
        return normal, float(normal @ centroid) + params[2] * size

    fit = minimize(lambda params: cost(*plane(params)), np.zeros(3), method="Nelder-Mead",
                   options={"xatol": 1e-4, "fatol": 1e-9, "maxfev": 300,
                            "initial_simplex": 0.05 * np.vstack([np.zeros(3), np.eye(3)])})
    return plane(fit.x)


def _symmetry_plane(samples, vertices, triangles, size):
    """Best mirror plane of a surface: (normal, offset, residual / size).

    Started from the principal axis of the samples whose mirror fits best (a symmetric
    shape has its plane's normal among its principal axes; head width and depth are close,
    so a slightly asymmetric head tilts them), then the plane's tilt and offset are fitted
    by Nelder-Mead to the trimmed mean squared distance of the mirrored samples from the
    surface (libigl's point-mesh distance; trimmed, so hair or a crooked cut does not pull).
    """
    import igl

    probe = samples[:: max(1, len(samples) // 3000)]
    triangles = np.ascontiguousarray(triangles, dtype=np.int64)

    def squared_gap(normal, offset):
        return igl.point_mesh_squared_distance(_mirror(probe, normal, offset), vertices, triangles)[0]

    def cost(normal, offset):
        squared = squared_gap(normal, offset)
        return float(np.mean(np.sort(squared)[: int(0.8 * len(squared))])) / size**2

    normal, offset = _refine_plane(cost, samples, size)
    return normal, offset, float(np.median(np.sqrt(squared_gap(normal, offset)))) / size


# ----------------------------------------------------------------------------- depth image


@dataclass
class _View:
    frame: np.ndarray  # rows x (left-ish), y (up-ish), z (towards the viewer)
    cell: float
    origin: np.ndarray  # (2,) image-plane coordinates of pixel (0, 0)
    surface: np.ndarray  # (H, W): depth of the front surface (the deepest point where nothing is)
    occupied: np.ndarray  # (H, W) bool: some surface is seen there


def _render(samples, frame, cell):
    """Orthographic depth image of the samples along ``frame[2]``."""
    projected = samples @ frame.T
    origin = projected[:, :2].min(axis=0) - 2 * cell
    ij = np.floor((projected[:, :2] - origin) / cell).astype(np.int64)
    width, height = ij.max(axis=0) + 3
    key = ij[:, 1] * width + ij[:, 0]
    depth = np.full(height * width, -np.inf)
    np.maximum.at(depth, key, projected[:, 2])
    depth = depth.reshape(height, width)
    # a pixel no sample fell in, between occupied ones, is a gap in the sampling, not an opening
    depth = np.where(np.isfinite(depth), depth, ndimage.grey_dilation(depth, size=3))
    occupied = np.isfinite(depth)
    # so is a pixel where only the far side of the head was sampled: close one-pixel pits
    surface = ndimage.grey_closing(np.where(occupied, depth, depth[occupied].min()), size=3)
    return _View(frame, cell, origin, surface, occupied)


def _disc(radius_px):
    r = int(np.ceil(radius_px))
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    return x**2 + y**2 <= radius_px**2


def _top_hat(view, size):
    """Depth below the grey closing of the image, and the pixels far enough inside the head to judge."""
    radius = _CLOSING_RADIUS * size / view.cell
    closed = ndimage.grey_closing(view.surface, footprint=_disc(radius))
    inside = ndimage.binary_erosion(ndimage.binary_fill_holes(view.occupied), structure=_disc(radius))
    return closed - view.surface, inside


@dataclass
class _Blob:
    pixels: np.ndarray  # (k, 2) column, row
    centre: np.ndarray  # (2,) image-plane coordinates
    width: float  # along x
    height: float  # along y
    depth: float  # deepest top-hat value


def _blobs(top_hat, inside, level, view, min_pixels):
    labels, count = ndimage.label((top_hat > level) & inside)
    found = []
    if count == 0:
        return found
    rows, cols = np.nonzero(labels)
    owner = labels[rows, cols] - 1
    order = np.argsort(owner, kind="stable")
    starts = np.searchsorted(owner[order], np.arange(count + 1))
    for b in range(count):  # one entry per connected region (a handful), not per pixel
        idx = order[starts[b]:starts[b + 1]]
        if len(idx) < min_pixels:
            continue
        pix = np.stack([cols[idx], rows[idx]], axis=1)
        xy = (pix + 0.5) * view.cell + view.origin
        found.append(_Blob(pix, xy.mean(axis=0), float(np.ptp(xy[:, 0]) + view.cell),
                           float(np.ptp(xy[:, 1]) + view.cell), float(top_hat[rows[idx], cols[idx]].max())))
    return found


def _find_openings(view, plane_x, nose_xy, size):
    """(mouth, eye_a, eye_b, eye level, mouth level, score), or None.

    The eyes are the mirror pair of blobs, well off the plane and wider than tall, at the
    deepest level that shows one; the mouth is the widest blob on the plane, at least twice as wide as tall,
    on the other side of the nose, at the deepest level that shows one, then followed to
    shallower levels while it stays a slit. They are looked for separately: a closed mouth
    is a shallow crease next to deep eye holes.
    """
    top_hat, inside = _top_hat(view, size)
    min_pixels = max(4, int((0.01 * size / view.cell) ** 2))
    levels = [(level, _blobs(top_hat, inside, level * size, view, min_pixels)) for level in _THRESHOLDS]
    eyes = None
    for level, blobs in levels:
        for a in blobs:
            for b in blobs:  # a handful of blobs a level
                if a.centre[0] <= b.centre[0] or a.centre[0] - plane_x < 0.1 * size \
                        or plane_x - b.centre[0] < 0.1 * size:
                    continue
                if min(a.width, b.width) < max(0.05 * size, a.height, b.height):  # an eye is wider than tall
                    continue
                mirrored = np.array([2 * plane_x - b.centre[0], b.centre[1]])
                mismatch = np.linalg.norm(a.centre - mirrored) / (0.5 * (a.width + b.width))
                height = 0.5 * (a.centre[1] + b.centre[1]) - nose_xy[1]
                if mismatch > 0.5 or not 0.1 * size < abs(height) < 0.8 * size:
                    continue
                if eyes is None or mismatch < eyes[2]:
                    eyes = (a, b, mismatch, level, height)
        if eyes is not None:
            break
    if eyes is None:
        return None
    eye_a, eye_b, mismatch, eye_level, eye_height = eyes
    mouth = None
    for level, blobs in levels:
        for blob in blobs:
            off_plane = abs(blob.centre[0] - plane_x) / blob.width
            below = blob.centre[1] - nose_xy[1]
            if off_plane > 0.2 or blob.width < 2 * blob.height or blob.width < 0.15 * size \
                    or below * eye_height >= 0 or not 0.1 * size < abs(below) < 0.8 * size:
                continue
            if mouth is None or blob.width > mouth[0].width:
                mouth = (blob, off_plane, level)
        if mouth is not None:
            break
    if mouth is None:
        return None
    mouth, off_plane, mouth_level = mouth
    # hysteresis: a mouth open in the middle only (a coarse mesh parts the lips there) goes on as a
    # crease to its corners; follow it to shallower levels while it keeps a slit's shape
    for level, blobs in levels:
        if level >= mouth_level:
            continue
        grown = [b for b in blobs if _contains(b, mouth)]  # thresholded regions nest: one holds it
        if len(grown) != 1:
            break
        blob = grown[0]
        if abs(blob.centre[0] - plane_x) > 0.2 * blob.width or blob.width < 2 * blob.height \
                or blob.height > 0.12 * size or blob.width > 0.8 * size:
            break
        mouth, off_plane, mouth_level = blob, abs(blob.centre[0] - plane_x) / blob.width, level
    return mouth, eye_a, eye_b, eye_level, mouth_level, mismatch + off_plane


def _contains(big, small):
    """Whether blob ``big`` holds the first pixel of blob ``small`` (blobs of a lower level contain those above)."""
    return bool(((big.pixels == small.pixels[0]).all(axis=1)).any())


def _visible_vertices(view, vertices, size, blobs):
    """Vertices on the front surface of the view outside the blobs, and a 2-d tree of their image positions.

    Outside: what shows through a hole (the inside of the back of the head) is not the rim.
    """
    local = vertices @ view.frame.T
    col, row = np.floor((local[:, :2] - view.origin) / view.cell).astype(np.int64).T
    height, width = view.surface.shape
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    visible = np.zeros(len(vertices), bool)
    visible[inside] = local[inside, 2] >= view.surface[row[inside], col[inside]] - 0.02 * size
    in_blob = np.zeros(view.surface.shape, bool)
    for blob in blobs:
        in_blob[blob.pixels[:, 1], blob.pixels[:, 0]] = True
    visible[inside] &= ~in_blob[row[inside], col[inside]]
    index = np.flatnonzero(visible)
    return index, cKDTree(local[index, :2])


def _nearest_visible(seen, xy):
    index, tree = seen
    return int(index[tree.query(xy)[1]])


def _extreme(view, blob, sign):
    """Image-plane point one cell beyond the blob's extreme along ``sign * x`` (the middle row among ties)."""
    x = blob.pixels[:, 0] * sign
    ties = blob.pixels[x == x.max()]
    pixel = ties[np.argsort(ties[:, 1])[len(ties) // 2]]
    return (pixel + 0.5) * view.cell + view.origin + [sign * view.cell, 0.0]


def _corner_pair(view, left_blob, right_blob, plane_x, left_rim=None, right_rim=None):
    """The two outer corners, the shorter side's made the mirror image of the longer's, and how unequal they were.

    A crease fades out before its corner, often more on one side: the symmetry plane says
    where the other corner is. Where a blob has a rim (a boundary loop: ``(k, 2)`` image
    positions of its vertices) reaching farther out than the blob, the rim's extreme is the
    corner's side.
    """
    left, right = _extreme(view, left_blob, +1), _extreme(view, right_blob, -1)
    if left_rim is not None:
        far = left_rim[np.argmax(left_rim[:, 0])]
        left = far if far[0] > left[0] else left
    if right_rim is not None:
        far = right_rim[np.argmin(right_rim[:, 0])]
        right = far if far[0] < right[0] else right
    reach_left, reach_right = left[0] - plane_x, plane_x - right[0]
    if reach_left >= reach_right:  # the shorter side's corner is the mirror image of the longer side's
        right = np.array([2 * plane_x - left[0], left[1]])
    else:
        left = np.array([2 * plane_x - right[0], right[1]])
    return left, right, abs(reach_left - reach_right) / max(reach_left, reach_right, 1e-12)


def _boundary_loops(mesh):
    """The mesh's boundary loops as vertex index arrays (none for a closed mesh)."""
    import igl

    from .mesh import triangulate

    return [np.asarray(loop, dtype=np.int64) for loop in igl.boundary_loop_all(triangulate(mesh.faces))]


def _rim(vertices, loops, view, skin, blob, size):
    """The boundary loop that rims ``blob``, or None.

    A rim: most of its vertices fall in the blob's box (grown by a quarter of its width),
    its centre lies within half the blob's width of the blob's, and it lies at the skin
    (the closed depth image), not deep inside the head (a mouth bag's inner loop).
    """
    best = None
    grow = 0.25 * blob.width
    low = blob.pixels.min(axis=0) * view.cell + view.origin - grow
    high = (blob.pixels.max(axis=0) + 1) * view.cell + view.origin + grow
    height, width = skin.shape
    for loop in loops:  # a handful of loops
        local = vertices[loop] @ view.frame.T
        inside = np.all((local[:, :2] >= low) & (local[:, :2] <= high), axis=1)
        gap = np.linalg.norm(local[:, :2].mean(axis=0) - blob.centre)
        if inside.mean() < 0.5 or gap > 0.5 * blob.width:
            continue
        col, row = np.floor((local[:, :2] - view.origin) / view.cell).astype(np.int64).T
        col, row = np.clip(col, 0, width - 1), np.clip(row, 0, height - 1)
        if np.median(skin[row, col] - local[:, 2]) > 0.03 * size:
            continue
        if best is None or gap < best[0]:
            best = (gap, loop)
    return None if best is None else best[1]


def _snap(view, skin, tree, xy):
    """The vertex nearest in 3-d to the skin's point seen at image position ``xy``.

    The skin is the closed depth image: it bridges a hole, so a point at a hole's edge
    is put on its rim, never on what shows through it.
    """
    height, width = skin.shape
    col, row = np.clip(np.floor((xy - view.origin) / view.cell).astype(np.int64), 0, [width - 1, height - 1])
    point = np.array([xy[0], xy[1], skin[row, col]]) @ view.frame
    return int(tree.query(point)[1])


# ----------------------------------------------------------------------------- the method


def head_frame(mesh, *, seed: int = 0) -> np.ndarray:
    """The head's own axes, found as :func:`find_landmarks` finds them.

    Parameters
    ----------
    mesh : Mesh
    seed : int

    Returns
    -------
    (3, 3) float64
        Rows: the subject's left, up and forward.

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> frame = head_frame(load_face_model().mesh())
    >>> [int(round(v)) for v in frame[1]], [int(round(v)) for v in frame[2]]   # Y up, facing +Z
    ([0, 1, 0], [0, 0, 1])
    """
    return find_landmarks(mesh, seed=seed).frame


def find_landmarks(mesh, *, seed: int = 0) -> Landmarks:
    """Find the nose tip, chin, mouth corners and outer eye corners of a neutral head.

    Geometry only (see the module's docstring): symmetry plane, facing direction, the
    openings (or creases) of the eyes and mouth, protrusion. Any units, any up axis, any
    topology or density.

    Parameters
    ----------
    mesh : Mesh
        A head (or face) with its front, eyes and mouth present.
    seed : int
        For the random surface samples.

    Returns
    -------
    Landmarks

    Raises
    ------
    FaceDriveError
        When no mirror pair of eyes and a mouth across the nose from them can be seen:
        the mesh is not a face, or not enough of one.

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> found = find_landmarks(load_face_model().mesh())
    >>> list(found.as_dict()) == list(LANDMARK_NAMES)
    True
    >>> bool(min(found.confidence.values()) > 0.5)
    True
    """
    mesh = as_mesh(mesh)
    rng = np.random.default_rng(seed)
    vertices = mesh.vertices
    triangles = mesh.triangles()
    rough, _ = _surface_samples(vertices, triangles, 20000, rng)
    size = float(np.sqrt(((rough - rough.mean(axis=0)) ** 2).sum(axis=1).mean()))
    if not size > 0:
        raise FaceDriveError(f"{mesh.source}: the mesh has no extent")
    cell = size / _PIXELS_PER_SIZE
    p = vertices[triangles]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
    count = int(np.clip(2.0 * area / cell**2, 2e5, 1e6))  # about two samples per pixel; pits are closed
    samples, _ = _surface_samples(vertices, triangles, count, rng)

    normal, offset, residual = _symmetry_plane(rough, vertices, triangles, size)
    for attempt, (nose, forward) in enumerate(_nose_and_facing(vertices, triangles, rough, normal, offset, size)):
        # a first frame: x along the plane normal, z the nose's facing
        frame = np.stack([normal, np.cross(forward, normal), forward])
        nose = _nose_tip(vertices, vertices[nose], frame, size)[0]  # a coarse nose's slope can stand out more
        try:
            found, view = _openings_in(frame, samples, cell, offset, vertices[nose], size, mesh.source)
            break
        except FaceDriveError:
            if attempt == _NOSE_CANDIDATES - 1:
                raise
    else:
        raise FaceDriveError(f"{mesh.source}: no eyes and mouth found around any protrusion on the symmetry plane: "
                             f"is this a face, seen whole?")
    normal, offset = view.frame[0], offset * float(view.frame[0] @ normal)  # turned over if it was upside down

    # the refined frame: up from the mouth to the eyes, in the plane; left = up x forward
    mouth, eye_a, eye_b, *_ = found
    seen = _visible_vertices(view, vertices, size, found[:3])
    eyes_3d = 0.5 * (vertices[_nearest_visible(seen, eye_a.centre)] + vertices[_nearest_visible(seen, eye_b.centre)])
    mouth_3d = vertices[_nearest_visible(seen, mouth.centre)]
    up = eyes_3d - mouth_3d
    up -= (up @ normal) * normal
    up /= np.linalg.norm(up)
    left = normal if np.cross(normal, up) @ view.frame[2] > 0 else -normal
    frame = np.stack([left, up, np.cross(left, up)])
    plane_x = offset * float(left @ normal)
    try:
        refined, refined_view = _openings_in(frame, samples, cell, plane_x, vertices[nose], size, mesh.source)
        found, view, plane_x = refined, refined_view, plane_x * float(refined_view.frame[0] @ left)
    except FaceDriveError:  # seen more from below, the lips' crease can hide: the first view saw everything
        plane_x = offset
    frame = view.frame  # x = y cross z: the subject's left, once the mouth is below the eyes
    mouth, eye_a, eye_b, eye_level, mouth_level, score = found  # eye_a is the one on +x: the subject's left

    # an opening's rim, where the mesh has one (a boundary loop at the front surface around the blob)
    skin = ndimage.grey_closing(view.surface, footprint=_disc(_CLOSING_RADIUS * size / view.cell))
    loops = _boundary_loops(mesh)
    mouth_rim, left_rim, right_rim = (_rim(vertices, loops, view, skin, blob, size) for blob in (mouth, eye_a, eye_b))
    rim_xy = None if mouth_rim is None else vertices[mouth_rim] @ frame[:2].T
    mouth_left, mouth_right, mouth_asymmetry = _corner_pair(view, mouth, mouth, plane_x, rim_xy, rim_xy)
    nearest_vertex = cKDTree(vertices)
    chosen = {"mouth_left": _snap(view, skin, nearest_vertex, mouth_left),
              "mouth_right": _snap(view, skin, nearest_vertex, mouth_right)}
    if left_rim is not None and right_rim is not None:  # the eyes' rims: their outer corners are rim vertices
        local = vertices @ frame.T
        chosen["eye_outer_left"] = int(left_rim[np.argmax(local[left_rim, 0])])
        chosen["eye_outer_right"] = int(right_rim[np.argmin(local[right_rim, 0])])
        reach = local[chosen["eye_outer_left"], 0] - plane_x, plane_x - local[chosen["eye_outer_right"], 0]
        eye_asymmetry = abs(reach[0] - reach[1]) / max(*reach, 1e-12)
        eye_level = max(eye_level, _THRESHOLDS[0])  # a hole's rim: as sure as the deepest opening
    else:
        eye_left, eye_right, eye_asymmetry = _corner_pair(view, eye_a, eye_b, plane_x)
        chosen["eye_outer_left"] = _snap(view, skin, nearest_vertex, eye_left)
        chosen["eye_outer_right"] = _snap(view, skin, nearest_vertex, eye_right)
    # the nose tip and the chin are points of the surface (the dense samples) on the symmetry plane, then their
    # nearest vertex: on a coarse mesh the vertex nearest the tip is not always the most forward vertex
    on_plane = np.abs(samples @ frame[0] - plane_x) < 2 * view.cell
    nose_prominence = _nose_tip(samples, vertices[nose], frame, size)[1]
    tip = _nose_tip(samples[on_plane], vertices[nose], frame, size)[0]
    chosen["nose_tip"] = int(nearest_vertex.query(samples[on_plane][tip])[1])
    profile = samples[on_plane]  # the symmetry line, as for the nose tip
    chin, chin_prominence = _chin(
        profile, frame, plane_x, 0.5 * (vertices[chosen["mouth_left"]] + vertices[chosen["mouth_right"]]),
        0.5 * (vertices[chosen["eye_outer_left"]] + vertices[chosen["eye_outer_right"]]), size)
    chosen["chin"] = int(nearest_vertex.query(profile[chin])[1])

    confidence = _confidences(vertices, chosen, frame, plane_x, residual, eye_level, mouth_level, score,
                              mouth_asymmetry, eye_asymmetry, nose_prominence, chin_prominence, size)
    # a landmark can be no surer than the mesh is fine around it: its vertex is only within half an edge
    edge = _edge_length_at(vertices, triangles)
    confidence = {name: value * _soft(edge[chosen[name]] / size, _FINE_EDGE, _COARSE_EDGE)
                  for name, value in confidence.items()}
    warnings = [f"{name}: low confidence {confidence[name]:.2f}; check it (facedrive landmarks --preview)"
                for name in LANDMARK_NAMES if confidence[name] < LOW_CONFIDENCE]
    return Landmarks({n: chosen[n] for n in LANDMARK_NAMES}, vertices[[chosen[n] for n in LANDMARK_NAMES]],
                     confidence, frame, size, residual, float(min(eye_level, mouth_level)), warnings)


def _openings_in(frame, samples, cell, plane_x, nose_point, size, source):
    """The openings seen along ``frame[2]``, with the frame turned over if they show it upside down."""
    view = _render(samples, frame, cell)
    nose_xy = nose_point @ frame[:2].T
    found = _find_openings(view, plane_x, nose_xy, size)
    if found is None:
        raise FaceDriveError(f"{source}: no eyes and mouth found (a mirror pair of openings or creases, and one on "
                             f"the symmetry plane across the nose from them): is this a face, seen whole?")
    if found[0].centre[1] > nose_xy[1]:  # upside down: the mouth is above the nose in this frame
        frame = np.stack([-frame[0], -frame[1], frame[2]])
        return _openings_in(frame, samples, cell, -plane_x, nose_point, size, source)
    return found, view


def _nose_and_facing(vertices, triangles, samples, normal, offset, size):
    """The vertices near the plane standing out most from the surface around them, with their facing in the plane.

    A few, best first and apart from each other: on a coarse mesh the chin can stand out
    more than the nose; the one whose view shows the eyes and mouth around it wins.
    """
    from .mesh import vertex_normals

    normals = vertex_normals(vertices[None], triangles)[0]
    centroid = samples.mean(axis=0)
    if np.sum((vertices - centroid) * normals) < 0:  # inward-wound mesh: turn the normals out
        normals = -normals
    near = np.flatnonzero(np.abs(vertices @ normal - offset) < _PLANE_BAND * size)
    if len(near) == 0:
        raise FaceDriveError("mesh: no vertex lies near its symmetry plane")
    neighbours = cKDTree(samples).query_ball_point(vertices[near], _NOSE_RADIUS * size)
    local_mean = np.array([samples[idx].mean(axis=0) if len(idx) else vertices[v]
                           for v, idx in zip(near, neighbours, strict=True)])  # the vertices near the plane only
    protrusion = np.einsum("ij,ij->i", vertices[near] - local_mean, normals[near])
    candidates = []
    for k in np.argsort(-protrusion):  # the best few, apart from each other (nose, chin, brow ridge)
        v = int(near[k])
        facing = normals[v] - (normals[v] @ normal) * normal
        if protrusion[k] <= 0 or len(candidates) == _NOSE_CANDIDATES:
            break
        if np.linalg.norm(facing) < 1e-6 or any(np.linalg.norm(vertices[v] - vertices[c]) < 0.2 * size
                                                for c, _ in candidates):
            continue
        candidates.append((v, facing / np.linalg.norm(facing)))
    if not candidates:
        raise FaceDriveError("mesh: nothing on its symmetry plane stands out of the surface (no nose)")
    return candidates


def _nose_tip(vertices, nose_point, frame, size):
    """The most forward of the points within ``_NOSE_RADIUS`` of the nose, and how far it stands before the rest."""
    near = np.flatnonzero(np.linalg.norm(vertices - nose_point, axis=1) < _NOSE_RADIUS * size)
    forward = vertices[near] @ frame[2]
    return int(near[np.argmax(forward)]), float(forward.max() - np.median(forward)) / size


def _chin(vertices, frame, plane_x, mouth, eyes, size):
    """The symmetry line's most forward-and-down point (``forward - up`` largest) below the mouth, of ``vertices``.

    Where the front of the chin turns under it (the menton). Looked for no farther below
    the mouth than the eyes are above it: the neck below would win otherwise.
    """
    local = vertices @ frame.T
    mouth_up, reach = mouth @ frame[1], (eyes - mouth) @ frame[1]
    band = np.flatnonzero((np.abs(local[:, 0] - plane_x) < _PLANE_BAND * size) & (local[:, 1] < mouth_up)
                          & (local[:, 1] > mouth_up - reach))
    if len(band) < 3:
        raise FaceDriveError("mesh: no surface on the symmetry line below the mouth (no chin)")
    value = local[band, 2] - local[band, 1]
    best = int(np.argmax(value))
    # how clearly it is the turn: the value falls off away from it along the profile
    others = np.abs(local[band, 1] - local[band[best], 1]) > 0.1 * size
    prominence = float(value[best] - value[others].max()) / size if others.any() else 0.0
    return int(band[best]), prominence


def _edge_length_at(vertices, triangles):
    """(n,) mean length of the edges at each vertex (0 where it has none)."""
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    length = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    total = np.bincount(edges.ravel(), weights=np.repeat(length, 2), minlength=len(vertices))
    count = np.bincount(edges.ravel(), minlength=len(vertices))
    return total / np.maximum(count, 1)


def _soft(value, good, bad):
    """1 at ``good`` and better, 0 at ``bad`` and worse, linear between."""
    return float(np.clip((bad - value) / (bad - good), 0.0, 1.0))


def _confidences(vertices, chosen, frame, plane_x, residual, eye_level, mouth_level, score, mouth_asymmetry,
                 eye_asymmetry, nose_prominence, chin_prominence, size):
    """0..1 per landmark: products of the evidence behind it, each mapped by a soft threshold."""
    local = vertices @ frame.T
    symmetric = _soft(residual, 0.01, 0.05)
    # deep openings (holes, pockets) are surer than shallow creases, but a crease is no reason to doubt
    eye_opening = 0.6 + 0.4 * _soft(-eye_level, -0.04, -0.003)
    mouth_opening = 0.6 + 0.4 * _soft(-mouth_level, -0.04, -0.003)
    layout = _soft(score, 0.2, 1.0)
    mouth_pair, eye_pair = _soft(mouth_asymmetry, 0.05, 0.4), _soft(eye_asymmetry, 0.05, 0.4)
    centred = _soft(abs(local[chosen["nose_tip"], 0] - plane_x) / size, 0.01, 0.05)
    chin_centred = _soft(abs(local[chosen["chin"], 0] - plane_x) / size, 0.01, 0.05)
    return {
        "nose_tip": symmetric * centred * _soft(-nose_prominence, -0.15, -0.03),
        "chin": symmetric * chin_centred * _soft(-chin_prominence, -0.02, 0.0),
        "mouth_left": symmetric * mouth_opening * layout * mouth_pair,
        "mouth_right": symmetric * mouth_opening * layout * mouth_pair,
        "eye_outer_left": symmetric * eye_opening * layout * eye_pair,
        "eye_outer_right": symmetric * eye_opening * layout * eye_pair,
    }


# ----------------------------------------------------------------------------- the take's side


@dataclass(frozen=True)
class MarkerLandmarks:
    """The take's markers that stand for the landmarks.

    Attributes
    ----------
    markers : dict of str -> str
        Landmark name -> marker name: the nose tip, chin and mouth corners and, with the
        take's motion, the outer eye corners.
    confidence : dict of str -> float
    frame : (3, 3) float64
        Rows: the actor's left, up and forward in the take's coordinates.
    warnings : list of str
    """

    markers: dict
    confidence: dict
    frame: np.ndarray
    warnings: list = field(default_factory=list)

    def report(self) -> str:
        """One line per landmark: its marker and confidence."""
        lines = [f"{name:>16s}  marker {self.markers[name]}  confidence {self.confidence[name]:.2f}"
                 for name in self.markers]
        lines.extend(f"warning: {w}" for w in self.warnings)
        return "\n".join(lines)


def find_landmark_markers(neutral, names, positions=None, *, up_hint=None, eye_width=None) -> MarkerLandmarks:
    """Which of a take's markers are the nose tip, the chin, the mouth corners and the outer eye corners.

    From the neutral marker cloud's geometry and, where given, its motion over the take:

    * the symmetry plane (as for a mesh: the best-mirroring principal axis, refined by
      Nelder-Mead on the mirrored markers' distance to the markers);
    * forward is the cloud's thinnest direction in the plane, turned so the face curves
      away from the viewer at its edges; up is the other, turned so the markers that move
      most over the take (the jaw, the lips) are at the bottom (or, without motion or
      when it is not clear, by the take's declared up axis ``up_hint``);
    * mouth: between the two neighbouring markers on the plane below the nose whose
      distance changes most over the take (the lips part), or the widest gap between
      them without motion; its corners are the outermost markers beside it, within 0.8
      nose heights of its centre (the face's own scale, whatever the marker density).
    * nose tip: the most forward marker on the plane; chin: the most forward-and-down on
      the plane below the lips, within 1.5 nose heights (the nose tip's height above the
      mouth) of the mouth (not a marker under the chin);
    * the outer eye corners, with motion only: where the head has them across
      (``eye_width`` times the mouth corners' reach, within a quarter), from just below the
      nose tip to 1.5 nose heights above it, the mirror pair that moves least over the
      take, weighed by how far it is from that reach (eye corners sit on the skull's rim;
      lids, brows and cheeks move). Its confidence says by how much the next pair moves
      more; where no marker sits on an eye corner a pair is found all the same, so
      :func:`facedrive.register.register_markers` reports them and uses them only when named.

    Parameters
    ----------
    neutral : (m, 3) float
        Neutral marker positions (stabilised).
    names : sequence of str, length m
    positions : (F, m, 3) float, optional
        The stabilised take, for the motion cues.
    up_hint : (3,) float, optional
        The take's declared up direction: used when the motion does not tell up from down.
    eye_width : float, optional
        The outer eye corners' distance apart over the mouth corners', from the head the
        take goes on (:func:`facedrive.register.register_markers` passes its mesh's);
        default :data:`_EYE_TO_MOUTH_WIDTH`, measured on heads.

    Returns
    -------
    MarkerLandmarks

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> rng = np.random.default_rng(0)
    >>> cloud = model.neutral[rng.choice(model.n_vertices, 3000, replace=False)]
    >>> cloud = cloud[cloud[:, 2] > np.quantile(cloud[:, 2], 0.7)]        # the front of the head
    >>> result = find_landmark_markers(cloud, [f"m{i}" for i in range(len(cloud))], up_hint=[0, 1, 0])
    >>> sorted(result.markers)
    ['chin', 'mouth_left', 'mouth_right', 'nose_tip']
    """
    neutral = np.asarray(neutral, dtype=np.float64)
    names = list(names)
    if neutral.ndim != 2 or neutral.shape[1] != 3 or len(neutral) != len(names):
        raise FaceDriveError(f"markers: expected ({len(names)}, 3) neutral positions, got {neutral.shape}")
    if len(neutral) < 8:
        raise FaceDriveError(f"markers: {len(neutral)} markers are too few to find the landmarks among; "
                             f"name them (--landmark-markers)")
    tree = cKDTree(neutral)
    spacing = float(np.median(tree.query(neutral, k=2)[0][:, 1]))
    centroid = neutral.mean(axis=0)

    def mirror_cost(normal, offset):
        gap = tree.query(_mirror(neutral, normal, offset))[0]
        return float(np.mean(np.sort(gap**2)[: int(0.8 * len(gap))])) / spacing**2

    normal, offset = _refine_plane(mirror_cost, neutral, spacing)
    residual = float(np.median(tree.query(_mirror(neutral, normal, offset))[0])) / spacing

    # in the plane: the cloud's long axis is up-down, its thin one front-back
    flat = neutral - centroid
    flat -= np.outer(flat @ normal, normal)
    _, vectors = np.linalg.eigh(flat.T @ flat)
    in_plane = [v for v in vectors.T if abs(v @ normal) < 0.5]
    forward, up = in_plane[0], in_plane[-1]
    x, u = (neutral - centroid) @ normal, (neutral - centroid) @ up
    f = (neutral - centroid) @ forward
    curvature = np.linalg.lstsq(np.stack([np.ones_like(x), x, u, x**2, u**2], axis=1), f, rcond=None)[0][3:]
    if curvature.sum() > 0:  # a face curves away from the viewer at its edges
        forward = -forward
    up_votes = []
    motion = None
    if positions is not None:
        take = np.asarray(positions, dtype=np.float64)
        motion = np.sqrt(np.nanmean(np.sum((take - neutral) ** 2, axis=2), axis=0))
        if np.isfinite(motion).all() and motion.std() > 0:
            up_votes.append(-float(np.corrcoef(u, motion)[0, 1]))  # the lower face moves more
        else:
            motion = None
    if up_hint is not None:  # the take's declared up axis
        hint = np.asarray(up_hint, dtype=np.float64)
        up_votes.append(float(np.clip(hint @ up / np.linalg.norm(hint), -1, 1)))
    if not up_votes:
        raise FaceDriveError("markers: no motion and no up axis to tell the face's top from its bottom")
    up_vote = up_votes[0] if len(up_votes) == 1 or abs(up_votes[0]) > 0.2 else up_votes[-1]
    if up_vote < 0:
        up = -up
    left = np.cross(up, forward)
    frame = np.stack([left, up, forward])
    local = (neutral - centroid) @ frame.T
    plane_x = float(offset - centroid @ normal) * float(left @ normal)

    on_plane = np.flatnonzero(np.abs(local[:, 0] - plane_x) < 0.4 * spacing)
    if len(on_plane) < 2:
        raise FaceDriveError("markers: fewer than two markers lie on the face's symmetry line (the nose tip and "
                             "chin); name the landmark markers (--landmark-markers)")
    nose = int(on_plane[np.argmax(local[on_plane, 2])])

    # the mouth: on the plane below the nose, between the two neighbours that part most
    below = on_plane[local[on_plane, 1] < local[nose, 1]]
    below = below[np.argsort(-local[below, 1])]
    if len(below) < 2:
        raise FaceDriveError("markers: too few markers on the symmetry line below the nose to find the mouth; "
                             "name the landmark markers (--landmark-markers)")
    if positions is not None:
        change = [np.sqrt(np.nanmean(np.sum(((take[:, a] - take[:, b]) - (neutral[a] - neutral[b])) ** 2, axis=1)))
                  for a, b in zip(below[:-1], below[1:], strict=True)]  # a handful of neighbour pairs
        lips = int(np.nanargmax(change))
    else:
        lips = int(np.argmax(-np.diff(local[below, 1])))
    upper, lower = below[lips], below[lips + 1]
    mouth_centre = 0.5 * (local[upper] + local[lower])
    # the face's own scale: the nose tip's height above the mouth. The corners lie within 0.8 of it of the
    # mouth's centre (a mouth is about 1.5 times as wide as the nose stands above it), the chin within 1.5
    nose_height = float(local[nose, 1] - mouth_centre[1])
    reach = max(1.25 * np.linalg.norm(local[upper] - local[lower]), 1.5 * spacing, 0.8 * nose_height)
    # the chin: the front of the chin where it turns under (most forward-and-down on the plane below the lips),
    # not a marker under the chin or on the neck
    chin_band = on_plane[(local[on_plane, 1] < local[lower, 1]) & (local[on_plane, 1] > mouth_centre[1]
                                                                    - 1.5 * nose_height)]
    chin = int(chin_band[np.argmax(local[chin_band, 2] - local[chin_band, 1])]) if len(chin_band) else \
        int(on_plane[np.argmin(local[on_plane, 1])])
    mouth_left, mouth_right = _outer_pair(local, mouth_centre, reach, plane_x)
    chosen = {"nose_tip": nose, "chin": chin, "mouth_left": mouth_left, "mouth_right": mouth_right}
    for name, index in chosen.items():
        if index is None:
            raise FaceDriveError(f"markers: no marker found for {name}; name the landmark markers "
                                 f"(--landmark-markers nose_tip=...,chin=...)")

    mirrored = local[mouth_right].copy()
    mirrored[0] = 2 * plane_x - mirrored[0]
    mouth_pair = _soft(np.linalg.norm(local[mouth_left] - mirrored) / spacing, 0.3, 1.5)
    symmetric = _soft(residual, 0.3, 1.0)
    agreeing = len(up_votes) == 1 or np.sign(up_votes[0]) == np.sign(up_votes[-1])
    oriented = _soft(-abs(up_vote), -0.3, 0.0) if agreeing else 0.3
    ahead = np.sort(local[on_plane, 2])
    nose_lead = (ahead[-1] - ahead[-2]) / spacing
    confidence = {"nose_tip": symmetric * _soft(-nose_lead, -0.3, 0.0),
                  "chin": symmetric * oriented,
                  "mouth_left": symmetric * oriented * mouth_pair,
                  "mouth_right": symmetric * oriented * mouth_pair}
    if motion is not None:
        eyes = _eye_corner_markers(local, motion, plane_x, chosen, nose_height, spacing,
                                   _EYE_TO_MOUTH_WIDTH if eye_width is None else float(eye_width))
        if eyes is not None:
            (chosen["eye_outer_left"], chosen["eye_outer_right"]), sure = eyes
            confidence["eye_outer_left"] = confidence["eye_outer_right"] = symmetric * oriented * sure
    warnings = [f"{name}: marker {names[chosen[name]]} has a low confidence {confidence[name]:.2f}; name it "
                f"(--landmark-markers {name}=MARKER)" for name in chosen if confidence[name] < LOW_CONFIDENCE]
    return MarkerLandmarks({n: names[chosen[n]] for n in chosen}, confidence, frame, warnings)


def _eye_corner_markers(local, motion, plane_x, chosen, nose_height, spacing, eye_width):
    """((left, right) marker rows, confidence) of the outer eye corners, or None.

    Where the head says they are across (``eye_width`` times the mouth corners' distance
    from the plane, within a quarter of it), from just below the nose tip's height to 1.5
    nose heights above it, a mirror pair (heights and reaches within a third of a nose
    height and of the reach): the pair that moves least over the take (the eye corners sit
    on the skull's rim; the brows, lids and cheeks around them move with expressions).
    Confidence: how much more the next-best pair moves, and how well the two mirror.
    """
    x = local[:, 0] - plane_x
    mouth = 0.5 * (x[chosen["mouth_left"]] - x[chosen["mouth_right"]])
    height = local[:, 1] - local[chosen["nose_tip"], 1]
    band = (height > -0.25 * nose_height) & (height < 1.5 * nose_height)
    across = np.abs(np.abs(x) / (eye_width * mouth) - 1.0) < 0.25
    taken = list(chosen.values())
    left = np.setdiff1d(np.flatnonzero(band & across & (x > 0)), taken)
    right = np.setdiff1d(np.flatnonzero(band & across & (x < 0)), taken)
    if not len(left) or not len(right):
        return None
    mirror_gap = np.hypot(height[left][:, None] - height[right][None], x[left][:, None] + x[right][None])
    pairs = mirror_gap < np.minimum(nose_height, eye_width * mouth) / 3
    if not pairs.any():
        return None
    # least motion, and nearest to where the head says (an eyelid marker beside the corner moves about as little)
    off = np.abs(np.abs(x) / (eye_width * mouth) - 1.0)
    cost = np.where(pairs, (motion[left][:, None] + motion[right][None]) * (1 + off[left][:, None] + off[right][None]),
                    np.inf)  # a handful by a handful
    order = np.argsort(cost, axis=None)
    best = np.unravel_index(order[0], cost.shape)
    runner_up = cost.ravel()[order[1]] if len(order) > 1 and np.isfinite(cost.ravel()[order[1]]) else np.inf
    # the runner-up that shares a marker with the best pair is the same call; compare with the best disjoint pair
    disjoint = np.where(pairs & (np.arange(len(left))[:, None] != best[0]) & (np.arange(len(right))[None] != best[1]),
                        cost, np.inf)
    runner_up = min(runner_up, disjoint.min()) if np.isfinite(disjoint.min()) else runner_up
    # motion within a tenth of the face's mean is no evidence (a take where only the jaw moves tells nothing here)
    floor = 0.1 * float(np.mean(motion)) * (1 + off[left[best[0]]] + off[right[best[1]]])
    margin = (runner_up + floor) / (cost[best] + floor) if floor > 0 else 1.0
    sure = _soft(-margin, -1.5, -1.0) * _soft(mirror_gap[best] / spacing, 0.3, 1.5)
    return (int(left[best[0]]), int(right[best[1]])), sure


def _outer_pair(local, centre, reach, plane_x):
    """The outermost marker on each side within ``reach`` of ``centre`` (seen from the front: a mouth wraps back
    at its corners) that lies more beside it than above or below."""
    offset = local - centre
    near = (np.linalg.norm(offset[:, :2], axis=1) < reach) & (np.abs(offset[:, 0]) > np.abs(offset[:, 1]))
    left = np.flatnonzero(near & (local[:, 0] > plane_x))
    right = np.flatnonzero(near & (local[:, 0] < plane_x))
    return (int(left[np.argmax(local[left, 0])]) if len(left) else None,
            int(right[np.argmin(local[right, 0])]) if len(right) else None)


# ----------------------------------------------------------------------------- preview


def render_landmarks(path, mesh, landmarks: Landmarks, *, dpi: float = 110.0) -> None:
    """Picture of the six landmarks over the mesh, seen from the head's own front and side.

    The mesh is turned into the head's frame first (:attr:`Landmarks.frame`), so a Z-up or
    turned mesh is shown upright; each landmark is labelled with its name and confidence,
    a low one in red.

    Parameters
    ----------
    path : str or Path
        ``.png``, ``.pdf`` or ``.svg``; written atomically.
    mesh : Mesh
    landmarks : Landmarks

    Examples
    --------
    >>> render_landmarks("/tmp/landmarks.png", mesh, find_landmarks(mesh))  # doctest: +SKIP
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .export.render import _camera, render_mesh  # the renderer's own camera, so the points line up
    from .files import atomic_write

    mesh = as_mesh(mesh)
    frame = landmarks.frame
    upright = mesh.vertices @ frame.T  # x left, y up, z forward: the renderer's Y-up, +Z-facing head
    points = landmarks.positions @ frame.T
    low, high = points.min(axis=0), points.max(axis=0)
    grow = 0.6 * (high - low).max()
    figure, axes = plt.subplots(1, 2, figsize=(12, 7), dpi=dpi)
    for ax, view in zip(axes, ("front", "side"), strict=True):
        camera = _camera(view)
        box = np.array([[x, y, z] for x in (low[0] - grow, high[0] + grow) for y in (low[1] - grow, high[1] + grow)
                        for z in (low[2] - grow, high[2] + grow)]) @ camera.T
        limits = ((box[:, 0].min(), box[:, 0].max()), (box[:, 1].min(), box[:, 1].max()))
        render_mesh(upright, mesh.faces, view=view, ax=ax, limits=limits)
        shown = points @ camera.T
        for j, name in enumerate(LANDMARK_NAMES):  # six labels
            sure = landmarks.confidence[name] >= LOW_CONFIDENCE
            ax.scatter(shown[j, 0], shown[j, 1], s=30, c="gold" if sure else "red", edgecolors="k", zorder=3)
            ax.annotate(f"{name} ({landmarks.confidence[name]:.2f})", shown[j, :2], xytext=(4, 3),
                        textcoords="offset points", fontsize=7, color="navy" if sure else "red", zorder=4)
        ax.set_title(f"{view}: landmarks (vertex, confidence)", fontsize=9)
    figure.tight_layout()
    atomic_write(path, lambda tmp: figure.savefig(tmp, format=str(path).rsplit(".", 1)[-1]))
    plt.close(figure)
