"""Feature vertices: the manual sets of the paper, random sets, and sets read from files.

Section 4.2 of the paper drives a face from 30, 60 or 120 vertices picked by an animator on
the sparse, mediate and dense face ("eyes, mouth, cheeks and chin"), from random vertices,
and from the manual set plus random extras (80 = 30 + 50, 210 = 60 + 150, 320 = 120 + 200).

The manual sets here are defined once, on the full 11,248-vertex ICT skin, as named points
in ``facedrive/data/features/ict_manual.json``, which
``scripts/build_manual_features.py`` derives from the model by :func:`derive_manual_points`:

1. the 68 Multi-PIE landmarks of the model (iBUG-68 order), named by part:
   ``jaw_00..16``, ``brow_r_0..4``, ``brow_l_0..4``, ``nose_bridge_0..3``,
   ``nose_base_0..4``, ``eye_r_0..5``, ``eye_l_0..5``, ``lip_outer_00..11``,
   ``lip_inner_0..7`` (``_r`` is the subject's right, at negative x);
2. the midpoint of every landmark contour segment (jaw line, brows, nose, eyelid loops,
   outer and inner lip loops): the vertex halfway, by arc length, along the shortest
   edge path between the two landmarks, named ``<contour>_<i>.5`` (``eye_r_1.5`` lies on
   the upper lid between ``eye_r_1`` and ``eye_r_2``). Edge paths stay on their own lip
   or lid, where a straight chord could snap to the opposite one;
3. points filling the cheeks, chin and forehead: farthest-point sampling (Euclidean, on
   the neutral) within each region, seeded with all points of 1 and 2 and with the
   vertices just outside the region, so that the fill keeps clear of the contours
   and the region's border; named ``cheek_r_00``, ..., in sampling order. Regions are
   front-facing vertices inside the jaw line, split by landmark heights and positions
   (:func:`_fill_regions`); points are sampled on the subject's right and mirrored.

The sets are nested (30 in 60 in 120 in 201, the last being every named point) and
mirror-symmetric; they are built from names (parts and counts listed in ``_SET_RULES``),
never from raw vertex numbers.
:func:`manual_features` maps a set onto a decimated resolution by nearest vertex on the
neutral, each point taking the nearest vertex not yet taken.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..errors import FaceDriveError, one_of
from ..limits import load_json
from ..mesh import edges as mesh_edges
from ..mesh import triangulate, vertex_normals
from .ict import FaceModel, load_face_model
from .resolutions import RESOLUTIONS, load_resolution
from .sampling import farthest_point_sample

__all__ = [
    "MANUAL_COUNTS",
    "derive_manual_points",
    "manual_points",
    "manual_features",
    "random_features",
    "manual_plus_random",
    "map_points_to_mesh",
    "load_feature_file",
]

#: Default manual set size per resolution: the paper's 30 / 60 / 120, and all 201 named points on the full skin.
MANUAL_COUNTS: dict[str, int] = {"sparse": 30, "mediate": 60, "dense": 120, "full": 201}

# Landmark parts in iBUG-68 order: (name, first landmark, count, closed contour)
_PARTS = (
    ("jaw", 0, 17, False),
    ("brow_r", 17, 5, False),
    ("brow_l", 22, 5, False),
    ("nose_bridge", 27, 4, False),
    ("nose_base", 31, 5, False),
    ("eye_r", 36, 6, True),
    ("eye_l", 42, 6, True),
    ("lip_outer", 48, 12, True),
    ("lip_inner", 60, 8, True),
)
_FILL_REGIONS = ("cheek_r", "cheek_l", "chin_r", "chin_l", "forehead_r", "forehead_l")
_FILL_COUNTS = {"cheek": 20, "chin": 6, "forehead": 9}  # per side

# What each set adds to the one before, by iBUG landmark number, contour midpoint
# ("part:i.5") and fill points ("region:count", the first ones in sampling order).
# Mirror pairs are always added together.
_SET_RULES: dict[int, dict] = {
    30: {
        "landmarks": [4, 8, 12, 17, 19, 21, 22, 24, 26, 33, 36, 39, 42, 45,
                      48, 50, 51, 52, 54, 56, 57, 58, 62, 66],
        "midpoints": ["eye_r:1.5", "eye_r:4.5", "eye_l:1.5", "eye_l:4.5"],
        "fill": {"cheek_r": 1, "cheek_l": 1},
    },
    60: {
        "landmarks": [2, 6, 10, 14, 18, 20, 23, 25, 27, 30, 31, 35, 37, 38, 40, 41, 43, 44, 46, 47,
                      49, 53, 55, 59, 61, 63, 65, 67],
        "midpoints": [],
        "fill": {"cheek_r": 1, "cheek_l": 1},
    },
    120: {
        "landmarks": [0, 1, 3, 5, 7, 9, 11, 13, 15, 16, 28, 29, 32, 34, 60, 64],
        "midpoints": ["eye_r:0.5", "eye_r:2.5", "eye_r:3.5", "eye_r:5.5",
                      "eye_l:0.5", "eye_l:2.5", "eye_l:3.5", "eye_l:5.5",
                      "brow_r:0.5", "brow_r:1.5", "brow_r:2.5", "brow_r:3.5",
                      "brow_l:0.5", "brow_l:1.5", "brow_l:2.5", "brow_l:3.5",
                      *[f"lip_outer:{i}.5" for i in range(12)], *[f"lip_inner:{i}.5" for i in range(8)]],
        "fill": {"cheek_r": 2, "cheek_l": 2, "chin_r": 1, "chin_l": 1, "forehead_r": 1, "forehead_l": 1},
    },
    201: {"landmarks": "rest", "midpoints": "rest", "fill": "rest"},
}


# ----------------------------------------------------------------------------- derivation


def derive_manual_points(model: FaceModel | None = None) -> dict:
    """Derive the named feature points and the nested sets on the full skin.

    This is the reproducible procedure behind ``ict_manual.json`` (see the module
    docstring); ``scripts/build_manual_features.py`` writes its result.

    Parameters
    ----------
    model : FaceModel, optional
        The full skin (default: the bundled model).

    Returns
    -------
    dict
        ``points``: name -> full-mesh vertex index (ordered: landmarks, midpoints, fill);
        ``region``: name -> part or region; ``landmark``: name -> iBUG number for the 68
        landmarks; ``sets``: str(count) -> list of names; ``defaults``: resolution -> count.

    Examples
    --------
    >>> d = derive_manual_points()  # doctest: +SKIP
    >>> len(d["sets"]["120"]), d["points"]["jaw_08"] == int(load_face_model().landmarks[8])  # doctest: +SKIP
    (120, True)
    """
    model = load_face_model() if model is None else model
    vertices = np.asarray(model.neutral, dtype=np.float64)
    lm = np.asarray(model.landmarks, dtype=np.int64)
    if lm.shape != (68,):
        raise FaceDriveError(f"model.landmarks: expected the 68 Multi-PIE landmarks, got shape {lm.shape}")

    points: dict[str, int] = {}
    region: dict[str, str] = {}
    landmark: dict[str, int] = {}
    for part, first, count, _ in _PARTS:
        for i in range(count):
            name = _landmark_name(part, i, count)
            points[name] = int(lm[first + i])
            region[name] = part
            landmark[name] = first + i

    graph = _edge_graph(vertices, model.faces)
    segments = [(part, i, int(lm[first + i]), int(lm[first + (i + 1) % count]))
                for part, first, count, closed in _PARTS for i in range(count if closed else count - 1)]
    sources = np.unique([a for _, _, a, _ in segments])
    _, pred = sp.csgraph.dijkstra(graph, indices=sources, return_predecessors=True)
    row = {int(v): i for i, v in enumerate(sources)}
    for part, i, a, b in segments:
        name = f"{part}_{i}.5"
        points[name] = _path_midpoint(pred[row[a]], vertices, a, b)
        region[name] = part

    seeds = np.fromiter(points.values(), dtype=np.int64)
    neighbours = _adjacency_lists(model.faces, len(vertices))
    mirror_tree = cKDTree(vertices)
    for reg, candidates in _fill_regions(vertices, model.faces, lm).items():
        # keep clear of the contours and of the region's own border (and the midline)
        outside = np.setdiff1d(neighbours(candidates), candidates)
        picks = farthest_point_sample(vertices, candidates, np.concatenate([seeds, outside]), _FILL_COUNTS[reg])
        _, mirrored = mirror_tree.query(vertices[picks] * np.array([-1.0, 1.0, 1.0]))
        for side, chosen in (("r", picks), ("l", mirrored)):
            for i, v in enumerate(chosen):
                name = f"{reg}_{side}_{i:02d}"
                points[name] = int(v)
                region[name] = f"{reg}_{side}"
    if len(set(points.values())) != len(points):
        raise FaceDriveError("derive_manual_points: two named points fell on the same vertex")
    sets = _build_sets(points, region)
    return {"points": points, "region": region, "landmark": landmark, "sets": sets,
            "defaults": dict(MANUAL_COUNTS)}


def _landmark_name(part: str, i: int, count: int) -> str:
    return f"{part}_{i:02d}" if count > 10 else f"{part}_{i}"


def _edge_graph(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    e = mesh_edges(faces)
    w = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    n = len(vertices)
    return sp.csr_matrix((np.concatenate([w, w]), (np.concatenate([e[:, 0], e[:, 1]]),
                                                    np.concatenate([e[:, 1], e[:, 0]]))), shape=(n, n))


def _path_midpoint(pred: np.ndarray, vertices: np.ndarray, a: int, b: int) -> int:
    """The vertex halfway by arc length along the shortest edge path from a to b.

    ``pred`` is the predecessor row of a Dijkstra search from ``a``.
    """
    path = [b]
    while path[-1] != a:  # walks one path of a few dozen edges
        prev = int(pred[path[-1]])
        if prev < 0:
            raise FaceDriveError(f"no edge path between vertices {a} and {b}")
        path.append(prev)
    path = np.array(path[::-1])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(vertices[path], axis=0), axis=1))])
    return int(path[np.argmin(np.abs(arc - arc[-1] / 2))])


def _fill_regions(vertices: np.ndarray, faces: np.ndarray, lm: np.ndarray) -> dict[str, np.ndarray]:
    """Vertex indices of the cheek, chin and forehead regions on the subject's right (x < 0).

    Candidates face forward (vertex normal z > 0.3) and lie, in the frontal (x, y) view,
    inside the jaw line (landmarks 0..16) closed upward by a forehead band reaching 1.5
    eye-to-brow heights above the brows. Then: forehead above the highest brow landmark
    and inside the outer brow ends (17, 26); chin below the lower lip (57) and inside
    landmarks 6 and 10; cheek the rest below the lower eyelids, outside the nose wings
    (31, 35) and, at mouth height, outside the mouth corners (48, 54). The left side is
    the mirror image (the ICT neutral is symmetric to 0.005 cm).
    """
    p = vertices[lm]
    brow_top = p[17:27, 1].max()
    eye_y = p[36:48, 1].mean()
    forehead_top = brow_top + 1.5 * (p[17:27, 1].mean() - eye_y)
    outline = np.concatenate([p[0:17, :2], [[p[16, 0], forehead_top], [p[0, 0], forehead_top]]])
    normals = vertex_normals(vertices, triangulate(faces))
    x, y = vertices[:, 0], vertices[:, 1]
    right = _inside_polygon(vertices[:, :2], outline) & (normals[:, 2] > 0.3) & (x < 0)
    forehead = right & (y > brow_top) & (x > p[17, 0])
    chin = right & (y < p[57, 1]) & (x > p[6, 0])
    lower_lid = p[[40, 41, 46, 47], 1].min()
    beside_nose = np.abs(x) > np.abs(p[[31, 35], 0]).max()
    beside_mouth = (np.abs(x) > np.abs(p[[48, 54], 0]).max()) | (y > p[33, 1])
    cheek = right & ~chin & (y < lower_lid) & beside_nose & beside_mouth
    return {"cheek": np.flatnonzero(cheek), "chin": np.flatnonzero(chin), "forehead": np.flatnonzero(forehead)}


def _adjacency_lists(faces: np.ndarray, n: int):
    """A function mapping vertex indices to the indices of all their neighbours."""
    e = mesh_edges(faces)
    adj = sp.csr_matrix((np.ones(2 * len(e), dtype=bool), (np.concatenate([e[:, 0], e[:, 1]]),
                                                            np.concatenate([e[:, 1], e[:, 0]]))), shape=(n, n))
    return lambda idx: np.unique(adj[idx].indices)


def _inside_polygon(xy: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: which points (n, 2) lie inside the closed polygon (k, 2)."""
    a = polygon
    b = np.roll(polygon, -1, axis=0)
    x, y = xy[:, :1], xy[:, 1:]
    crosses = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return (crosses & (x < x_cross)).sum(axis=1) % 2 == 1


def _build_sets(points: dict[str, int], region: dict[str, str]) -> dict[str, list[str]]:
    by_landmark = {}
    parts = {part: (first, count) for part, first, count, _ in _PARTS}
    for part, (first, count) in parts.items():
        for i in range(count):
            by_landmark[first + i] = _landmark_name(part, i, count)
    midpoints = [n for n in points if region[n] in parts and n.endswith(".5")]
    fills = {reg: [n for n in points if region[n] == reg] for reg in _FILL_REGIONS}
    chosen: list[str] = []
    used_fill = {reg: 0 for reg in _FILL_REGIONS}
    sets = {}
    for size, rule in _SET_RULES.items():
        if rule["landmarks"] == "rest":
            chosen += [by_landmark[i] for i in range(68) if by_landmark[i] not in chosen]
        else:
            chosen += [by_landmark[i] for i in rule["landmarks"]]
        if rule["midpoints"] == "rest":
            chosen += [n for n in midpoints if n not in chosen]
        else:
            chosen += [m.replace(":", "_") for m in rule["midpoints"]]
        for reg in _FILL_REGIONS:
            upto = len(fills[reg]) if rule["fill"] == "rest" else used_fill[reg] + rule["fill"].get(reg, 0)
            chosen += fills[reg][used_fill[reg]:upto]
            used_fill[reg] = upto
        if len(chosen) != size or len(set(chosen)) != size:
            raise FaceDriveError(f"manual set {size}: the rules give {len(chosen)} names ({len(set(chosen))} unique)")
        sets[str(size)] = list(chosen)
    return sets


# ----------------------------------------------------------------------------- the data file


@lru_cache(maxsize=1)
def _manual_data() -> dict:
    with resources.as_file(resources.files("facedrive") / "data" / "features" / "ict_manual.json") as p:
        return load_json(p)


def manual_points(count: int | None = None) -> tuple[np.ndarray, list[str]]:
    """A manual set on the full 11,248-vertex skin, as stored in ``ict_manual.json``.

    Parameters
    ----------
    count : int, optional
        30, 60, 120 or 201 (default 201, every named point).

    Returns
    -------
    indices : (count,) int64
        Full-mesh vertex indices.
    names : list of str
        One name per index (see the module docstring).

    Examples
    --------
    >>> idx, names = manual_points(30)
    >>> len(idx), names[1]
    (30, 'jaw_08')
    """
    data = _manual_data()
    count = MANUAL_COUNTS["full"] if count is None else count
    key = str(count)
    if isinstance(count, bool):
        raise FaceDriveError(f"count must be an integer, got {count!r}")
    one_of(key, tuple(data["sets"]), "count (points of a manual set)")
    names = list(data["sets"][key])
    return np.array([data["points"][n] for n in names], dtype=np.int64), names


def map_points_to_mesh(positions, vertices) -> np.ndarray:
    """Each point's nearest mesh vertex, all distinct.

    Points are placed in order; one whose nearest vertex is taken gets the nearest free one.

    Parameters
    ----------
    positions : (m, 3) array
        Points to place (e.g. named points on the full neutral).
    vertices : (N, 3) array, N >= m
        The mesh vertices (e.g. a decimated neutral).

    Returns
    -------
    (m,) int64
        Distinct vertex indices.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [2, 0, 0]])
    >>> map_points_to_mesh(np.array([[0.1, 0, 0], [0.2, 0, 0]]), v).tolist()
    [0, 1]
    """
    positions = np.asarray(positions, dtype=np.float64)
    vertices = np.asarray(vertices, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3 or vertices.ndim != 2 or vertices.shape[1] != 3:
        raise FaceDriveError(
            f"positions and vertices must be (m, 3) and (N, 3), got {positions.shape}, {vertices.shape}"
        )
    if len(positions) > len(vertices):
        raise FaceDriveError(f"cannot place {len(positions)} distinct points on {len(vertices)} vertices")
    tree = cKDTree(vertices)
    k = min(len(vertices), 16)
    _, near = tree.query(positions, k=k)
    near = near.reshape(len(positions), k)
    taken: set[int] = set()
    out = np.empty(len(positions), dtype=np.int64)
    for i in range(len(positions)):  # a few hundred named points at most, in priority order
        free = [int(v) for v in near[i] if int(v) not in taken]
        if not free:  # all 16 nearest are taken: search the whole mesh
            order = np.argsort(np.linalg.norm(vertices - positions[i], axis=1), kind="stable")
            free = [int(v) for v in order if int(v) not in taken]
        out[i] = free[0]
        taken.add(free[0])
    return out


def manual_features(resolution: str, count: int | None = None, model: FaceModel | None = None,
                    cache_dir=None) -> tuple[np.ndarray, list[str]]:
    """The manual feature vertices of a resolution (paper, section 4.2).

    Parameters
    ----------
    resolution : {"sparse", "mediate", "dense", "full"}
    count : int, optional
        30, 60, 120 or 201; default the paper's count for the resolution
        (:data:`MANUAL_COUNTS`: 30, 60, 120; 201 on the full skin).
    model : FaceModel, optional
        The mesh to place the points on (default ``load_resolution(resolution)``).
    cache_dir : str or Path, optional
        Passed to :func:`~facedrive.datasets.load_resolution`.

    Returns
    -------
    indices : (count,) int64
        Distinct vertex indices into the resolution's mesh.
    names : list of str

    Examples
    --------
    >>> idx, names = manual_features("full", 120)
    >>> len(set(idx.tolist())), names[0]
    (120, 'jaw_04')
    """
    one_of(resolution, RESOLUTIONS, "resolution")
    full_idx, names = manual_points(MANUAL_COUNTS[resolution] if count is None else count)
    if resolution == "full" and model is None:
        return full_idx, names
    target = load_resolution(resolution, cache_dir=cache_dir) if model is None else model
    positions = load_face_model().neutral[full_idx]
    return map_points_to_mesh(positions, target.neutral), names


def random_features(n_vertices: int, count: int, seed: int, exclude=None) -> np.ndarray:
    """``count`` distinct random vertices, seeded.

    The draw is a seeded permutation of the allowed vertices, so with the same seed a
    smaller ``count`` gives a prefix of a larger one (growing extra-label curves, fig. 14).

    Parameters
    ----------
    n_vertices : int
        Vertices are drawn from ``0 .. n_vertices - 1``.
    count : int
    seed : int
    exclude : array of int, optional
        Vertices never drawn (e.g. the manual set).

    Returns
    -------
    (count,) int64

    Examples
    --------
    >>> random_features(100, 5, seed=0).shape
    (5,)
    >>> bool(np.array_equal(random_features(100, 3, seed=1), random_features(100, 5, seed=1)[:3]))
    True
    """
    for name, value in (("n_vertices", n_vertices), ("count", count), ("seed", seed)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise FaceDriveError(f"{name}: expected an integer, got {value!r}")
    if n_vertices < 1 or count < 0 or seed < 0:
        raise FaceDriveError(f"n_vertices must be >= 1, count and seed >= 0; got {n_vertices}, {count}, {seed}")
    allowed = np.ones(n_vertices, dtype=bool)
    if exclude is not None:
        ex = np.asarray(exclude, dtype=np.int64).ravel()
        if ex.size and (ex.min() < 0 or ex.max() >= n_vertices):
            raise FaceDriveError(f"exclude: indices must lie in 0..{n_vertices - 1}")
        allowed[ex] = False
    pool = np.flatnonzero(allowed)
    if count > len(pool):
        raise FaceDriveError(f"count: cannot draw {count} distinct vertices from the {len(pool)} allowed")
    return np.random.default_rng(seed).permutation(pool)[:count].astype(np.int64)


def manual_plus_random(resolution: str, n_extra: int, seed: int, count: int | None = None,
                       model: FaceModel | None = None, cache_dir=None) -> tuple[np.ndarray, list[str]]:
    """The manual set plus ``n_extra`` random vertices from the rest of the head (section 4.2).

    The paper's final choices are 30 + 50 (sparse), 60 + 150 (mediate), 120 + 200 (dense).

    Parameters
    ----------
    resolution : {"sparse", "mediate", "dense", "full"}
    n_extra : int
    seed : int
    count, model, cache_dir
        As for :func:`manual_features`.

    Returns
    -------
    indices : (count + n_extra,) int64
        The manual vertices first, then the extras.
    names : list of str
        Manual names, then ``random_000``, ``random_001``, ...

    Examples
    --------
    >>> idx, names = manual_plus_random("full", 200, seed=0, count=120)
    >>> len(idx), names[-1]
    (320, 'random_199')
    """
    manual, names = manual_features(resolution, count, model=model, cache_dir=cache_dir)
    n_vertices = model.n_vertices if model is not None else (
        RESOLUTIONS[resolution] if resolution != "full" else load_face_model().n_vertices)
    extra = random_features(n_vertices, n_extra, seed, exclude=manual)
    return np.concatenate([manual, extra]), names + [f"random_{i:03d}" for i in range(len(extra))]


# ----------------------------------------------------------------------------- feature files


def load_feature_file(path, n_vertices: int) -> tuple[np.ndarray, list[str] | None]:
    """Read a feature vertex set (marker list) from a file.

    Formats (those of :func:`facedrive.motion.markers.read_index_file`, the one reader of
    every name -> index file): a JSON list of indices; a JSON object name -> index (names
    kept, file order); CSV rows ``name,index``; or text / CSV with indices separated by
    commas, whitespace or newlines (``#`` starts a comment). Indices are 0-based.

    Parameters
    ----------
    path : str or Path
    n_vertices : int
        Vertex count of the mesh; every index must lie in ``0 .. n_vertices - 1``.

    Returns
    -------
    indices : (m,) int64
    names : list of str, or None
        Names from a JSON object, else None.

    Raises
    ------
    FaceDriveError
        If the file is missing or unparsable, or an index is not an integer, out of range
        or repeated, or there is none; the message names the file and the bad index.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "markers.txt"
    >>> _ = p.write_text("3, 1\\n7\\n")
    >>> load_feature_file(p, 10)
    (array([3, 1, 7]), None)
    """
    from ..errors import positive_int
    from ..motion.markers import read_index_file

    n_vertices = positive_int(n_vertices, "n_vertices")
    # the one reader of name -> index files, so --markers, --anchors and --map agree
    names, values = read_index_file(path, what="feature vertex indices")
    labels = names if names is not None else [f"entry {i}" for i in range(len(values))]
    bad = [(label, v) for label, v in zip(labels, values, strict=True) if v >= n_vertices]
    if bad:
        raise FaceDriveError(
            f"{path}: {bad[0][0]}: index {bad[0][1]} is out of range 0..{n_vertices - 1} "
            f"({len(bad)} index(es) out of range)"
        )
    idx = np.array(values, dtype=np.int64)
    uniq, counts = np.unique(idx, return_counts=True)
    if (counts > 1).any():
        rep = uniq[counts > 1]
        raise FaceDriveError(f"{path}: index {int(rep[0])} is repeated ({len(rep)} repeated index(es))")
    return idx, names
