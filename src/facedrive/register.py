"""Register a take's markers on a mesh: the marker map, made from a few landmarks.

The set-up step of a facial solver (Vicon Shogun's or Faceware's): put each of the actor's
markers on the point of the mesh's skin where it belongs. The steps:

1. **Neutral.** Stabilise the take on its most rigid markers and take the window of frames
   closest to the median pose (:mod:`facedrive.motion.auto`), in the mesh's units and axes.
2. **Initial pose.** A least-squares similarity (Umeyama) fit of the landmark markers onto
   their landmark vertices (three to six: nose tip, mouth corners, outer eye corners,
   chin). Without landmarks they are found on both sides (:mod:`facedrive.landmarks`):
   the six on the mesh from its geometry, the nose tip, chin and mouth corners among the
   markers from the neutral cloud's symmetry, shape and motion (or named by the user).
   The similarity takes any axes and units, so neither side's declared axes matter.
3. **Robust ICP against the surface.** Each marker's closest point on the *front-facing
   skin* (libigl's point-mesh squared distance), weighted by Tukey's biweight of its
   distance; landmarks keep pulling to their vertices; a weighted similarity fit; repeat
   until the pose stops changing. Optionally a non-rigid step after it: a smooth
   (Gaussian-kernel, regularised) displacement field that carries the landmarks onto their
   vertices and every other marker toward the surface, to absorb the actor's proportions.
4. **Projection.** Each (aligned) marker is bound to its closest point of the front skin:
   the polygon and the corner weights of the point (barycentric on the polygon's triangle,
   written over all the polygon's corners, the fourth being 0 on a quad).

*Front-facing skin*: faces whose normal points towards the markers (within 95 degrees of
the direction from the mesh's centre to the aligned markers' centroid) and that can be
seen from that direction and most of a cone of directions around it (an orthographic
depth buffer per direction): the inside of the mouth and the eye pockets, the backs of
the ears and the underside of the chin are excluded.

The result reports each marker's distance to the surface and warns about markers far from
it or on top of one another; a registration that does not converge raises
:class:`FaceDriveError` with its residual instead of returning a poor map, after trying
the landmarks' left and right swapped (their mirror pairs across the markers' symmetry
plane) and saying whether that fits: a left/right mix-up or a mirrored mesh, by name.

The mesh-side partner for driving, the automatic anchors, is :mod:`facedrive.anchors`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .errors import FaceDriveError, positive_int, positive_number
from .mesh import Mesh, as_mesh
from .motion import Take, stabilise
from .motion.auto import NEUTRAL_AUTO, choose_neutral_frames, choose_stable_markers
from .motion.markers import SurfacePoint
from .motion.stabilise import _procrustes
from .surface_points import SurfacePoints

__all__ = ["Registration", "register_markers", "render_registration", "front_skin", "check_landmark_markers", "SNAPS"]

#: How :func:`register_markers` binds a marker: to its closest surface point, or to a vertex.
SNAPS = ("surface", "vertex")

_FRONT_COS = np.cos(np.radians(95.0))  # the sides of the jaw face sideways: keep them; the back is out
_CONE_DEGREES = 35.0
_MAX_RESCALE = 1.25  # the ICP may correct the landmark (or unit) scale by this factor, not more
_CONE_DIRECTIONS = 8
_VISIBLE_IN = 5  # of the 1 + 8 directions: pockets are seen from 1-3, oblique skin (jaw sides) from 5


@dataclass(frozen=True)
class Registration:
    """A registered marker map and how well it fits.

    Attributes
    ----------
    mapping : dict of str -> SurfacePoint or int
        The marker map (surface points, or vertices with ``snap="vertex"``).
    names : list of str
    aligned : (m, 3)
        The actor's neutral markers after the fit, in the mesh's frame.
    points : (m, 3)
        Their bound points on the mesh.
    distance : (m,)
        Marker-to-surface distance, mesh units.
    scale, rotation, translation
        The similarity actor -> mesh.
    neutral_frames : slice
    iterations : int
    converged : bool
    warnings : list of str
    landmark_error : (l,)
        Distance of each landmark marker's bound point from its landmark vertex.
    front : (T,) bool over ``mesh.triangles()``, or None
        The front skin the markers were bound to (where :func:`facedrive.refine.refine_map`
        may move them).
    units : str
        The mesh's units (``mesh_units``), in which the summary prints the distances.
    """

    mapping: dict
    names: list
    aligned: np.ndarray
    points: np.ndarray
    distance: np.ndarray
    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    neutral_frames: slice
    iterations: int
    converged: bool
    warnings: list = field(default_factory=list)
    landmark_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    front: np.ndarray | None = None
    #: The mesh's units, in which the distances and landmark errors are given.
    units: str = "cm"

    def report(self) -> str:
        """Per-marker residuals, one line each, then the summary."""
        lines = [f"{n:>20s}  {d:.3f} {self.units}" for n, d in zip(self.names, self.distance, strict=True)]
        lines.append(self.summary())
        return "\n".join(lines)

    def summary(self) -> str:
        text = (f"registered {len(self.names)} markers in {self.iterations} iterations: distance to the surface "
                f"mean {self.distance.mean():.3f} {self.units}, max {self.distance.max():.3f} {self.units} "
                f"({self.names[int(self.distance.argmax())]}), scale {self.scale:.4g}")
        if len(self.landmark_error):
            text += f"; landmarks off their vertices by {self.landmark_error.mean():.3f} {self.units} on average"
        return text


# ----------------------------------------------------------------------------- geometry


def _face_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    p = vertices[triangles]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(length > 0, length, 1.0)


def _basis(direction: np.ndarray) -> np.ndarray:
    """Rows a, b, u: an orthonormal frame with u = direction."""
    u = direction / np.linalg.norm(direction)
    helper = np.array([0.0, 1.0, 0.0]) if abs(u[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    a = np.cross(helper, u)
    a /= np.linalg.norm(a)
    return np.stack([a, np.cross(u, a), u])


# barycentric sample points of a triangle for the depth buffer: corners, edge midpoints, centre
_SAMPLES = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5],
                     [1 / 3, 1 / 3, 1 / 3]])


def _visible(vertices: np.ndarray, triangles: np.ndarray, direction: np.ndarray, cell: float) -> np.ndarray:
    """(T,) bool: the triangle's centre is in front in an orthographic depth buffer along ``direction``."""
    frame = _basis(direction)
    points = np.einsum("sk,tkc->tsc", _SAMPLES, vertices[triangles])  # (T, S, 3)
    projected = points @ frame.T
    ij = np.floor(projected[..., :2] / cell).astype(np.int64)
    ij -= ij.reshape(-1, 2).min(axis=0)
    width = int(ij[..., 1].max()) + 1
    key = ij[..., 0] * width + ij[..., 1]
    depth = projected[..., 2]
    buffer = np.full(int(key.max()) + 1, -np.inf)
    np.maximum.at(buffer, key.ravel(), depth.ravel())
    centre = -1
    return depth[:, centre] >= buffer[key[:, centre]] - 1.5 * cell


def front_skin(mesh, direction, *, cone_degrees: float = _CONE_DEGREES) -> np.ndarray:
    """Triangles of the front-facing, visible skin seen from ``direction``.

    Parameters
    ----------
    mesh : Mesh
    direction : (3,) array
        Towards the viewer (the markers), e.g. ``[0, 0, 1]`` for a face looking along +Z.
    cone_degrees : float
        Half-angle of the cone of extra view directions a face must also be seen from
        (most of them): this is what excludes mouth and eye pockets, which are seen only
        straight on, through their opening.

    Returns
    -------
    (T,) bool over ``mesh.triangles()``

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> mesh = load_face_model().mesh()
    >>> front = front_skin(mesh, [0.0, 0.0, 1.0])
    >>> bool(0.2 < front.mean() < 0.8)
    True
    """
    mesh = as_mesh(mesh)
    direction = np.asarray(direction, dtype=np.float64)
    if direction.shape != (3,) or not np.isfinite(direction).all() or np.linalg.norm(direction) == 0:
        raise FaceDriveError(f"direction: expected a non-zero 3-vector, got {direction!r}")
    direction = direction / np.linalg.norm(direction)
    triangles = mesh.triangles()
    vertices = mesh.vertices
    normals = _face_normals(vertices, triangles)
    edge = np.linalg.norm(vertices[triangles[:, 1]] - vertices[triangles[:, 0]], axis=1)
    cell = float(np.median(edge))
    frame = _basis(direction)
    tilt = np.radians(positive_number(cone_degrees, "cone_degrees"))
    angles = 2 * np.pi * np.arange(_CONE_DIRECTIONS) / _CONE_DIRECTIONS
    cone = [direction] + [np.cos(tilt) * frame[2] + np.sin(tilt) * (np.cos(t) * frame[0] + np.sin(t) * frame[1])
                          for t in angles]
    seen = np.sum([_visible(vertices, triangles, d, cell) for d in cone], axis=0)
    return (normals @ direction > _FRONT_COS) & (seen >= _VISIBLE_IN)


def _triangle_weights(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of points (on or near) their triangles: (m, 3), clipped, summing to 1."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    v0, v1, v2 = b - a, c - a, points - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    denom = np.where(np.abs(d00 * d11 - d01**2) > 0, d00 * d11 - d01**2, 1.0)
    v = (d11 * d20 - d01 * d21) / denom
    w = (d00 * d21 - d01 * d20) / denom
    weights = np.clip(np.stack([1 - v - w, v, w], axis=1), 0.0, 1.0)
    return weights / weights.sum(axis=1, keepdims=True)


# ----------------------------------------------------------------------------- registration


def _tukey(distance: np.ndarray, scale: float) -> np.ndarray:
    r = distance / max(scale, 1e-12)
    return np.where(r < 1, (1 - r**2) ** 2, 0.0)


def _neutral(take: Take, neutral_frames, stable_markers):
    from .motion.frames import parse_frame_range

    stable = choose_stable_markers(take).names if stable_markers is None else list(stable_markers)
    stabilisation = stabilise(take, stable_markers=stable)
    positions = stabilisation.positions
    if neutral_frames == NEUTRAL_AUTO:
        # no map yet, so no mesh term: the median pose, as docs/real-captures.md measured the registration with
        frames = choose_neutral_frames(positions, take.frame_rate, policy="median").frames
    else:
        frames = parse_frame_range(neutral_frames, take.n_frames)
    window = positions[frames]
    seen = np.isfinite(window).all(axis=2).any(axis=0)
    if seen.sum() < 3:
        raise FaceDriveError(f"{take.source}: fewer than 3 markers are seen in the neutral frames "
                             f"{frames.start}:{frames.stop}; no registration is possible")
    with np.errstate(invalid="ignore"):
        neutral = np.nanmean(window, axis=0)
    return neutral, seen, frames, positions


def _check_landmarks(landmarks, take: Take, n_vertices: int) -> dict:
    landmarks = dict(landmarks)
    if len(landmarks) < 3:
        raise FaceDriveError(f"landmarks: at least 3 are needed (nose tip, mouth corners, outer eye corners, "
                             f"chin), got {len(landmarks)}")
    absent = [n for n in landmarks if n not in take.marker_names]
    if absent:
        raise FaceDriveError(f"landmarks: {', '.join(absent[:5])} not in the take {take.source}")
    for name, v in landmarks.items():
        if isinstance(v, SurfacePoint):
            raise FaceDriveError(f"landmarks: '{name}' must name a vertex index, not a surface point")
        if not 0 <= int(v) < n_vertices:
            raise FaceDriveError(f"landmarks: '{name}' names vertex {v}, outside the mesh's 0..{n_vertices - 1}")
    return {n: int(v) for n, v in landmarks.items()}


def _smooth_field(points: np.ndarray, displacement: np.ndarray, weights: np.ndarray, width: float,
                  smoothing: float) -> np.ndarray:
    """A Gaussian-kernel displacement field through weighted targets, evaluated at the points."""
    kernel = np.exp(-((points[:, None] - points[None]) ** 2).sum(-1) / (2 * width**2))
    system = kernel + smoothing * np.diag(1.0 / np.maximum(weights, 1e-3))
    return kernel @ np.linalg.solve(system, displacement)


_LANDMARK_WEIGHT = 2.0  # a landmark counts as two surface matches: it is the user's (or the detector's) word


@dataclass
class _Fit:
    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    aligned: np.ndarray
    front: np.ndarray
    front_tris: np.ndarray
    iterations: int
    rigid_rms: float
    failure: str | None  # why the fit is refused, or None


def _similarity_icp(mesh, actor, lm_rows, lm_vertices, spacing, tolerance, max_iterations) -> _Fit:
    """Similarity from the landmarks, then robust ICP against the front skin (steps 2 and 3)."""
    vertices = mesh.vertices
    scale, rotation, translation, valid = _procrustes(actor[lm_rows], vertices[lm_vertices], None, True)
    if not valid:
        raise FaceDriveError("landmarks: the landmark markers are collinear; pick ones that span the face")
    initial_scale = float(scale)

    def pose(points):
        return scale * points @ rotation.T + translation

    aligned = pose(actor)
    direction = aligned.mean(axis=0) - vertices.mean(axis=0)
    triangles = mesh.triangles()
    front = front_skin(mesh, direction)
    if not front.any():
        raise FaceDriveError(f"{mesh.source}: no front-facing skin towards the markers; check the mesh's axes")
    front_tris = triangles[front]
    converged = False
    iterations = 0
    for _ in range(max_iterations):
        iterations += 1
        sq, _, closest = _closest(aligned, vertices, front_tris)
        distance = np.sqrt(sq)
        robust = 4.685 * max(1.4826 * float(np.median(distance)), 0.1 * spacing)
        w = _tukey(distance, robust)
        source = np.concatenate([actor, actor[lm_rows]])
        target = np.concatenate([closest, vertices[lm_vertices]])
        weight = np.concatenate([w, np.full(len(lm_rows), _LANDMARK_WEIGHT)])
        if weight.sum() == 0 or np.count_nonzero(weight) < 3:
            break
        s_new, r_new, t_new, valid = _procrustes(source, target, weight, True)
        if not valid:
            break
        moved = np.linalg.norm(pose(actor) - (s_new * actor @ r_new.T + t_new), axis=1).max()
        scale, rotation, translation = float(s_new), r_new, t_new
        aligned = pose(actor)
        if moved < 1e-3 * spacing:  # a hundredth of a millimetre on a face: the pose has stopped
            converged = True
            break
    # judged on the similarity fit: the non-rigid step would pull any cloud onto the surface
    rigid_rms = float(np.sqrt(_closest(aligned, vertices, front_tris)[0].mean()))
    # a cloud that is not this face fits only by shrinking onto it: the scale gives it away
    rescaled = abs(np.log(scale / initial_scale)) > np.log(_MAX_RESCALE)
    failure = ("did not converge" if not converged else
               f"changed the scale by {100 * (scale / initial_scale - 1):+.0f}% from the initial fit" if rescaled
               else "converged to a poor fit" if rigid_rms > tolerance else None)
    return _Fit(scale, rotation, translation, aligned, front, front_tris, iterations, rigid_rms, failure)


def _mirror_pairs(actor, lm_rows, spacing):
    """Pairs (i, j) of landmark rows that are each other's mirror images across the markers' symmetry plane."""
    from .landmarks import _mirror, _refine_plane

    tree = cKDTree(actor)

    def cost(normal, offset):
        gap = tree.query(_mirror(actor, normal, offset))[0]
        return float(np.mean(np.sort(gap**2)[: int(0.8 * len(gap))])) / spacing**2

    normal, offset = _refine_plane(cost, actor, spacing)
    points = actor[lm_rows]
    mirrored = _mirror(points, normal, offset)
    pairs = []
    for i in range(len(points)):  # six landmarks at most
        gap = np.linalg.norm(points - mirrored[i], axis=1)
        j = int(np.argmin(gap))
        off_plane = abs(points[i] @ normal - offset) > 0.5 * spacing
        if i < j and off_plane and gap[j] < 0.5 * spacing:
            pairs.append((i, j))
    return pairs


def check_landmark_markers(landmark_markers, take: Take) -> dict | None:
    """``landmark_markers`` (landmark name -> the take's marker) checked against the take, before any work.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.motion import Take
    >>> take = Take(np.zeros((2, 2, 3)), ["Nose", "Chin"], 30.0)
    >>> check_landmark_markers({"chin": "Chin"}, take)
    {'chin': 'Chin'}
    """
    from .landmarks import LANDMARK_NAMES

    if landmark_markers is None:
        return None
    named = dict(landmark_markers)
    unknown = [n for n in named if n not in LANDMARK_NAMES]
    if unknown:
        raise FaceDriveError(f"--landmark-markers: unknown landmark name {unknown[0]!r}; the names are "
                             f"{', '.join(LANDMARK_NAMES)}")
    absent = [m for m in named.values() if m not in take.marker_names]
    if absent:
        raise FaceDriveError(f"--landmark-markers: marker {absent[0]!r} is not among the markers of {take.source}")
    return named


def _eye_to_mouth_width(mesh, head_landmarks):
    """The head's outer eye corners' distance apart over its mouth corners', or None without all four."""
    names = ("eye_outer_left", "eye_outer_right", "mouth_left", "mouth_right")
    if not all(n in head_landmarks for n in names):
        return None
    v = mesh.vertices[[int(head_landmarks[n]) for n in names]]
    mouth = float(np.linalg.norm(v[2] - v[3]))
    return float(np.linalg.norm(v[0] - v[1])) / mouth if mouth > 0 else None


def _automatic_landmarks(mesh, names, actor, stabilised, mesh_up_axis, landmark_markers, head_landmarks):
    """Marker -> vertex for the landmarks found (or named) on both sides, their left/right pairs, and warnings."""
    from .landmarks import LANDMARK_NAMES, find_landmark_markers, find_landmarks

    warnings = []
    if head_landmarks is None:
        found = find_landmarks(mesh)
        head_landmarks = found.vertices
        warnings += [f"mesh landmarks: {w}" for w in found.warnings]
    unknown = [n for n in list(head_landmarks) + list(landmark_markers or {}) if n not in LANDMARK_NAMES]
    if unknown:
        raise FaceDriveError(f"landmarks: unknown landmark name {unknown[0]!r}; the names are "
                             f"{', '.join(LANDMARK_NAMES)}")
    named = dict(landmark_markers or {})
    absent = [m for m in named.values() if m not in names]
    if absent:
        raise FaceDriveError(f"--landmark-markers: marker {absent[0]!r} is not in the take (or not seen in its "
                             f"neutral frames)")
    if len(named) < len(LANDMARK_NAMES):
        try:
            up = np.eye(3)[1 if mesh_up_axis == "y" else 2]
            markers = find_landmark_markers(actor, names, stabilised, up_hint=up,
                                            eye_width=_eye_to_mouth_width(mesh, head_landmarks))
        except FaceDriveError as error:
            if len(named) < 3:
                raise FaceDriveError(f"{error}; or pass --landmarks") from None
            markers = None
        if markers is not None:
            warnings += [f"take landmarks: {w}" for w in markers.warnings]
            # the eye corners found among the markers are reported, not used: where no marker sits on an eye
            # corner the least-moving mirror pair near it is found all the same, and a landmark pulls its marker
            # onto the corner vertex; four landmarks fix the similarity
            eyes = [n for n in ("eye_outer_left", "eye_outer_right") if n in markers.markers and n not in named]
            if eyes:
                warnings.append("take landmarks: " + ", ".join(
                    f"{n}={markers.markers[n]} (confidence {markers.confidence[n]:.2f})" for n in eyes)
                    + " found but not used; name them (--landmark-markers) to use them")
            named = {**{n: m for n, m in markers.markers.items() if n not in eyes}, **named}
    used = {n: m for n, m in named.items() if n in head_landmarks}
    if len(set(used.values())) < len(used):
        raise FaceDriveError(f"landmarks: one marker stands for two landmarks ({used}); name them "
                             f"(--landmark-markers)")
    landmarks = {marker: int(head_landmarks[name]) for name, marker in used.items()}
    rows = list(landmarks)
    pairs = [(rows.index(used[a]), rows.index(used[b])) for a, b in
             (("mouth_left", "mouth_right"), ("eye_outer_left", "eye_outer_right")) if a in used and b in used]
    warnings.append("landmarks found automatically: " + ", ".join(f"{n}={m}" for n, m in used.items())
                    + "; check the preview, or name them (--landmark-markers) or pass --landmarks")
    return landmarks, pairs, warnings


def register_markers(mesh, take: Take, landmarks=None, *, neutral_frames=NEUTRAL_AUTO, stable_markers=None,
                     mesh_units: str = "cm", mesh_up_axis: str = "y", nonrigid: bool = True,
                     snap: str = "surface", max_iterations: int = 50, tolerance: float | None = None,
                     far: float | None = None, landmark_markers=None, head_landmarks=None) -> Registration:
    """Register a take's markers on a mesh: neutral, similarity from landmarks, robust ICP, projection.

    Parameters
    ----------
    mesh : Mesh
        The neutral face.
    take : Take
    landmarks : dict of str -> int, optional
        Marker name -> vertex index for three to six easy markers. Without them the
        landmarks are found on both sides: on the mesh by :func:`facedrive.landmarks.find_landmarks`
        (or ``head_landmarks``), among the markers by
        :func:`facedrive.landmarks.find_landmark_markers` (or ``landmark_markers``).
    neutral_frames : "auto" or str or slice
    stable_markers : sequence of str, optional
        For the stabilisation before the neutral is taken (default: chosen automatically).
    mesh_units, mesh_up_axis : str
        The mesh's conventions; the take is converted to them.
    nonrigid : bool
        Follow the similarity ICP with the smooth non-rigid step.
    snap : {"surface", "vertex"}
        Bind each marker to its closest surface point, or to the nearest vertex of it.
    max_iterations : int
    tolerance : float, optional
        RMS marker-to-surface distance after the similarity fit above which the
        registration is refused (default: half the markers' median nearest-neighbour
        spacing: a face that fits the mesh is much closer, a wrong pose or a wrong mesh is
        not).
    far : float, optional
        Warn about markers farther than this from the surface (default: half the spacing).
    landmark_markers : dict of str -> str, optional
        Landmark name (:data:`facedrive.landmarks.LANDMARK_NAMES`) -> marker name, for the
        markers the user knows; the others are looked for.
    head_landmarks : dict of str -> int, optional
        Landmark name -> vertex, as ``facedrive landmarks`` writes (default: found).

    Returns
    -------
    Registration

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.motion import Take
    >>> model = load_face_model()
    >>> picked = model.landmarks[[8, 30, 36, 45, 48, 54, 19, 24, 2, 14]]     # 10 face points
    >>> actor = (model.neutral[picked] * 10.0)[None].repeat(5, axis=0)       # in mm, 5 frames
    >>> names = [f"m{i}" for i in range(10)]
    >>> take = Take(actor, names, 30.0, units="mm", up_axis="y")
    >>> reg = register_markers(model.mesh(), take, dict(zip(names[:4], picked[:4].tolist())),
    ...                        stable_markers=names[1:5])
    >>> bool(reg.distance.max() < 0.05)   # cm: on the surface
    True
    """
    from .errors import one_of
    from .motion.io import UNITS

    mesh = as_mesh(mesh)
    if not isinstance(take, Take):
        raise FaceDriveError(f"take: expected a facedrive.motion.Take, got {type(take).__name__}")
    one_of(mesh_units, UNITS, "mesh_units")
    one_of(snap, SNAPS, "snap")
    max_iterations = positive_int(max_iterations, "max_iterations")
    automatic = landmarks is None
    if landmarks is not None:
        landmarks = _check_landmarks(landmarks, take, mesh.n_vertices)
    landmark_markers = check_landmark_markers(landmark_markers, take)
    take = take.to_units(mesh_units).to_up_axis(mesh_up_axis)
    neutral, seen, frames, stabilised = _neutral(take, neutral_frames, stable_markers)
    names = [n for n, ok in zip(take.marker_names, seen, strict=True) if ok]
    actor = neutral[seen]
    spacing = float(np.median(cKDTree(actor).query(actor, k=2)[0][:, 1]))
    tolerance = 0.5 * spacing if tolerance is None else positive_number(tolerance, "tolerance")
    far = 0.5 * spacing if far is None else positive_number(far, "far")
    warnings = []
    pairs = []  # left/right landmark marker pairs, for the diagnosis of a swap
    if automatic:
        landmarks, pairs, found_warnings = _automatic_landmarks(mesh, names, actor, stabilised[:, seen],
                                                                mesh_up_axis, landmark_markers, head_landmarks)
        landmarks = _check_landmarks(landmarks, take, mesh.n_vertices)
        warnings += found_warnings

    vertices = mesh.vertices
    lm_rows = np.array([names.index(n) for n in landmarks], dtype=np.int64)
    lm_vertices = np.array(list(landmarks.values()), dtype=np.int64)
    fit = _similarity_icp(mesh, actor, lm_rows, lm_vertices, spacing, tolerance, max_iterations)
    if fit.failure is not None:
        if not pairs:
            pairs = _mirror_pairs(actor, lm_rows, spacing)
        swapped = lm_vertices.copy()
        for a, b in pairs:
            swapped[[a, b]] = lm_vertices[[b, a]]
        hint = ""
        if pairs:
            retry = _similarity_icp(mesh, actor, lm_rows, swapped, spacing, tolerance, max_iterations)
            named = ", ".join(f"{names[lm_rows[a]]}<->{names[lm_rows[b]]}" for a, b in pairs)
            if retry.failure is None:
                hint = (f"; with the landmarks' left and right swapped ({named}) it fits (RMS {retry.rigid_rms:.3g} "
                        f"{mesh_units}): the landmarks name the wrong sides, or the mesh is mirrored")
            else:
                hint = f"; swapping the landmarks' left and right ({named}) does not fit either"
        raise FaceDriveError(
            f"registration {fit.failure} after {fit.iterations} iterations: RMS marker-to-surface distance "
            f"{fit.rigid_rms:.3g} {mesh_units} after the similarity fit (tolerance {tolerance:.3g}){hint}; "
            f"no map written")
    scale, rotation, translation, aligned = fit.scale, fit.rotation, fit.translation, fit.aligned
    front, front_tris, converged, iterations = fit.front, fit.front_tris, True, fit.iterations
    lm_weight = _LANDMARK_WEIGHT
    if nonrigid:
        for _ in range(3):
            sq, _, closest = _closest(aligned, vertices, front_tris)
            target = closest.copy()
            target[lm_rows] = vertices[lm_vertices]
            weight = _tukey(np.sqrt(sq), 4 * spacing)
            weight[lm_rows] = lm_weight
            aligned = aligned + _smooth_field(aligned, target - aligned, weight, width=2 * spacing, smoothing=0.3)

    sq, tri_index, closest = _closest(aligned, vertices, front_tris)
    distance = np.sqrt(sq)
    mapping, points = _bind(mesh, closest, np.flatnonzero(front)[tri_index], names, snap)
    for j in np.flatnonzero(distance > far):
        warnings.append(f"marker {names[j]} is {distance[j]:.3g} {mesh_units} from the surface (over {far:.3g})")
    for a, b in sorted(cKDTree(points).query_pairs(0.1 * spacing)):
        warnings.append(f"markers {names[a]} and {names[b]} landed within {0.1 * spacing:.3g} {mesh_units} "
                        f"of each other")
    landmark_error = np.linalg.norm(points[lm_rows] - vertices[lm_vertices], axis=1)
    return Registration(mapping, names, aligned, points, np.linalg.norm(points - aligned, axis=1), scale,
                        rotation, translation, frames, iterations, converged, warnings, landmark_error, front,
                        mesh_units)


def _closest(points, vertices, triangles):
    import igl

    return igl.point_mesh_squared_distance(np.ascontiguousarray(points, dtype=np.float64), vertices,
                                           np.ascontiguousarray(triangles, dtype=np.int64))


def _bind(mesh: Mesh, closest: np.ndarray, triangle: np.ndarray, names, snap: str):
    corners = mesh.triangles()[triangle]
    tri_weights = _triangle_weights(closest, mesh.vertices[corners])
    if snap == "vertex":
        vertices = corners[np.arange(len(corners)), np.argmax(tri_weights, axis=1)]
        return {n: int(v) for n, v in zip(names, vertices, strict=True)}, mesh.vertices[vertices]
    bound = SurfacePoints.on_triangles(mesh, triangle, tri_weights)
    sizes = np.count_nonzero(mesh.faces[bound.faces] >= 0, axis=1)
    mapping = {n: SurfacePoint(int(f), tuple(float(x) for x in np.round(w[:k], 12)))
               for n, f, w, k in zip(names, bound.faces, bound.weights, sizes, strict=True)}
    return mapping, np.einsum("mk,mkc->mc", tri_weights, mesh.vertices[corners])


# ----------------------------------------------------------------------------- preview


def render_registration(path, mesh, registration: Registration, *, dpi: float = 110.0) -> None:
    """Picture of the registered markers over the mesh, front and side, with their names.

    Parameters
    ----------
    path : str or Path
        ``.png``, ``.pdf`` or ``.svg``; written atomically.
    mesh : Mesh
    registration : Registration

    Examples
    --------
    >>> render_registration("/tmp/map.png", mesh, registration)  # doctest: +SKIP
    """
    import matplotlib

    from .export.render import _camera, new_figure, render_mesh  # the renderer's own camera, so markers line up
    from .files import atomic_write

    mesh = as_mesh(mesh)
    figure = new_figure(12, 7, dpi)  # the one figure factory: Agg, no pyplot state
    axes = [figure.add_subplot(1, 2, i + 1) for i in range(2)]
    # only the head around the markers: the marker box grown by half its size
    low, high = registration.points.min(axis=0), registration.points.max(axis=0)
    grow = 0.5 * (high - low).max()
    for ax, view in zip(axes, ("front", "side"), strict=True):
        camera = _camera(view)
        box = np.array([[x, y, z] for x in (low[0] - grow, high[0] + grow) for y in (low[1] - grow, high[1] + grow)
                        for z in (low[2] - grow, high[2] + grow)]) @ camera.T
        limits = ((box[:, 0].min(), box[:, 0].max()), (box[:, 1].min(), box[:, 1].max()))
        render_mesh(mesh.vertices, mesh.faces, view=view, ax=ax, limits=limits)
        shown = registration.points @ camera.T
        # markers behind the head (side view, far cheek) would be drawn over it: skip them
        front = np.ones(len(shown), bool) if view == "front" else shown[:, 2] >= np.percentile(shown[:, 2], 40)
        colours = matplotlib.colormaps["viridis"](np.clip(registration.distance / max(registration.distance.max(), 1e-9), 0, 1))
        ax.scatter(shown[front, 0], shown[front, 1], s=14, c=colours[front], edgecolors="k", linewidths=0.4, zorder=3)
        for j in np.flatnonzero(front):
            ax.annotate(registration.names[j], shown[j, :2], xytext=(3, 2), textcoords="offset points", fontsize=5.5,
                        color="navy", zorder=4)
        ax.set_title(f"{view}: {len(registration.names)} markers, mean distance {registration.distance.mean():.3f}",
                     fontsize=9)
    figure.tight_layout()
    atomic_write(path, lambda tmp: figure.savefig(tmp, format=str(path).rsplit(".", 1)[-1]))
