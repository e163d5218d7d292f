"""The ICT face model at the three resolutions of the paper: sparse, mediate and dense.

The paper (section 4) tests on a *sparse* face of 620 vertices, a *mediate* face of 3,220
and a *dense* face of 6,174. Here all three are derived from the bundled 11,248-vertex ICT
skin surface (:func:`~facedrive.datasets.load_face_model`) by edge-collapse decimation, so
that every face of the model -- neutral, each identity mode, each expression blendshape --
exists at every resolution and a low-resolution face is exactly the full face seen at fewer
vertices.

How the decimation works
------------------------
*Half-edge collapses*: an edge ``(r, k)`` is collapsed by deleting vertex ``r`` and
re-attaching its triangles to ``k``, which keeps its original position. Every decimated
vertex is therefore one vertex of the full mesh, and the barycentric embedding of the
decimated mesh in the full one is a selection: the transfer matrix ``T`` of shape
``(n_low, 11248)`` has a single 1 per row, and ``low_shape = T @ full_shape`` carries the
neutral, all identity modes and all blendshapes over with no interpolation error.

The cost of a collapse is ``(edge length + quadric error) * importance``: the quadric
error (Garland and Heckbert 1997, area-weighted, with extra planes through the boundary
edges) keeps the shape, the edge length keeps triangles well shaped, and the importance
``1 + motion_gain * motion`` -- ``motion`` the RMS displacement of a vertex over the 53
expression blendshapes, scaled to [0, 1] -- keeps the mesh dense where the face moves
(lips, eyelids, brows, cheeks, jaw) and coarse on the skull and neck. A collapse is refused
if it would delete a Multi-PIE landmark (so all 68 landmarks survive at every resolution),
break manifoldness (link condition), flip or fold a triangle, leave a triangle much thinner
than before, move a boundary vertex off its boundary, or shrink a boundary loop (the mouth
opening, the two eye openings, the neck) below ``min_loop`` vertices. Collapses are applied
in rounds of vertex-disjoint edges that are cheapest in their neighbourhood, all vectorised.

Why not a library simplifier: on this mesh ``fast_simplification`` moves vertices off the
surface and leaves slivers (smallest angles of 1 to 3 degrees) or, with borders preserved,
keeps all 212 boundary vertices (a third of a 620-vertex face); ``igl.decimate`` collapses
to midpoints and shrinks each eye opening to 5 vertices at 620. Neither keeps landmarks.

Results are cached on disk (``$FACEDRIVE_CACHE`` or ``~/.cache/facedrive``) as an ``.npz``
file keyed by a hash of the input arrays and the parameters.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..errors import FaceDriveError
from ..files import atomic_write
from ..mesh import connected_components, triangulate
from .ict import FaceModel, load_face_model

__all__ = [
    "RESOLUTIONS",
    "Decimation",
    "decimate_face_model",
    "load_decimation",
    "load_resolution",
    "default_cache_dir",
    "check_triangle_mesh",
]

#: Target vertex counts: the paper's sparse, mediate and dense faces, and the full skin.
RESOLUTIONS: dict[str, int] = {"sparse": 620, "mediate": 3220, "dense": 6174, "full": 11248}

_ALGORITHM = "half-edge-collapse-v1"
_DEFAULTS = {
    "motion_gain": 3.0,
    "geometry_weight": 2.0,
    "boundary_weight": 10.0,
    "min_loop": 8,
    "max_normal_turn_deg": 45.0,
    "min_angle_deg": 12.0,
    "batch_quantile": 0.05,
}


@dataclass(frozen=True)
class Decimation:
    """A decimated face model together with its embedding in the full model.

    Attributes
    ----------
    model : FaceModel
        The decimated model; ``faces`` are triangles (F, 3), ``uv``/``face_uv`` are None.
    full_vertices : (n,) int64
        ``model.neutral[i] == full.neutral[full_vertices[i]]``: the full-mesh vertex that
        each decimated vertex is.
    name : str
        Resolution name (``"sparse"``, ...) or ``"custom"``.
    build_seconds : float
        Time the decimation took when it was built (also kept in the cache).
    n_full : int
        Vertex count of the full mesh it came from.
    """

    model: FaceModel
    full_vertices: np.ndarray
    name: str
    build_seconds: float
    n_full: int

    @property
    def transfer(self) -> sp.csr_matrix:
        """The transfer matrix ``T`` of shape (n, N_full): ``low = T @ full``.

        Each row holds the barycentric weights of a decimated vertex on the full mesh; with
        half-edge collapses that is a single 1 at ``full_vertices[i]``.
        """
        n = len(self.full_vertices)
        return sp.csr_matrix(
            (np.ones(n), self.full_vertices, np.arange(n + 1)), shape=(n, self.n_full)
        )

    def transfer_shape(self, full_shape) -> np.ndarray:
        """Carry a full-mesh shape over: ``T @ full_shape``.

        Parameters
        ----------
        full_shape : (N_full, 3) or (K, N_full, 3) array
            Vertex positions or deltas on the full mesh (a face, a mode, a motion sequence).

        Returns
        -------
        (n, 3) or (K, n, 3) array

        Examples
        --------
        >>> from facedrive.datasets import load_decimation, load_face_model
        >>> sparse = load_decimation("sparse")  # doctest: +SKIP
        >>> sparse.transfer_shape(load_face_model().expressions).shape  # doctest: +SKIP
        (53, 620, 3)
        """
        x = np.asarray(full_shape)
        if x.ndim not in (2, 3) or x.shape[-2] != self.n_full:
            raise FaceDriveError(
                f"full_shape: expected shape (N, 3) or (K, N, 3) with N = {self.n_full}, got {x.shape}"
            )
        return x[..., self.full_vertices, :]


def default_cache_dir() -> Path:
    """``$FACEDRIVE_CACHE`` if set, else ``~/.cache/facedrive``."""
    env = os.environ.get("FACEDRIVE_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "facedrive"


def load_resolution(name: str, root=None, cache_dir=None) -> FaceModel:
    """The ICT face model at one of the paper's resolutions.

    Parameters
    ----------
    name : {"sparse", "mediate", "dense", "full"}
        620, 3,220 or 6,174 vertices (see :data:`RESOLUTIONS`); ``"full"`` is the bundled
        11,248-vertex skin itself.
    root : str or Path, optional
        The ``ict-facekit`` folder, to start from the full model (80 identity modes)
        instead of the bundled subset; see :func:`~facedrive.datasets.load_face_model`.
    cache_dir : str or Path, optional
        Where the decimation is cached (default :func:`default_cache_dir`). Built once,
        in a second or two, then read back.

    Returns
    -------
    FaceModel
        With triangle faces (F, 3) for the decimated resolutions and every identity mode
        and blendshape carried over.

    Examples
    --------
    >>> from facedrive.datasets import load_resolution
    >>> sparse = load_resolution("sparse")  # doctest: +SKIP
    >>> sparse.neutral.shape, sparse.faces.shape[1]  # doctest: +SKIP
    ((620, 3), 3)
    """
    return load_decimation(name, root=root, cache_dir=cache_dir).model


def load_decimation(name: str, root=None, cache_dir=None) -> Decimation:
    """Like :func:`load_resolution`, but also return the embedding in the full model.

    Returns
    -------
    Decimation
        ``.model``, ``.full_vertices`` (n,), ``.transfer`` (sparse (n, N_full)).

    Examples
    --------
    >>> from facedrive.datasets import load_decimation, load_face_model
    >>> dense = load_decimation("dense")  # doctest: +SKIP
    >>> full = load_face_model()  # doctest: +SKIP
    >>> bool(abs(dense.transfer @ full.neutral - dense.model.neutral).max() == 0)  # doctest: +SKIP
    True
    """
    if name not in RESOLUTIONS:
        raise FaceDriveError(f"resolution: unknown name '{name}'; choose from {', '.join(RESOLUTIONS)}")
    full = load_face_model() if root is None else load_face_model(root)  # one lru_cache entry
    if name == "full":
        n = full.n_vertices
        return Decimation(full, np.arange(n, dtype=np.int64), "full", 0.0, n)
    return _cached_decimation(full, name, cache_dir)


def decimate_face_model(model: FaceModel, n_vertices: int, *, motion_gain: float = _DEFAULTS["motion_gain"],
                        geometry_weight: float = _DEFAULTS["geometry_weight"],
                        boundary_weight: float = _DEFAULTS["boundary_weight"],
                        min_loop: int = _DEFAULTS["min_loop"],
                        max_normal_turn_deg: float = _DEFAULTS["max_normal_turn_deg"],
                        min_angle_deg: float = _DEFAULTS["min_angle_deg"],
                        batch_quantile: float = _DEFAULTS["batch_quantile"]) -> Decimation:
    """Decimate a face model to ``n_vertices`` by half-edge collapses (no caching).

    Parameters
    ----------
    model : FaceModel
        The full model (any polygons; they are fan-triangulated).
    n_vertices : int
        Vertex count of the result, ``3 < n_vertices <= model.n_vertices``.
    motion_gain : float
        Importance of a vertex is ``1 + motion_gain * motion`` (motion in [0, 1] from the
        expression blendshapes); 0 decimates by geometry alone.
    geometry_weight : float
        Weight of the quadric shape error (cm) against the edge length (cm) in the cost.
    boundary_weight : float
        Quadric weight of the planes through boundary edges (keeps openings' shape).
    min_loop : int
        A boundary loop is never shrunk below this many vertices.
    max_normal_turn_deg, min_angle_deg : float
        A collapse may not turn a triangle's normal by more than this, nor leave a
        triangle with a smaller angle than ``min_angle_deg`` (unless it had one before).
    batch_quantile : float
        Per round, only the cheapest fraction of edges compete (smaller: closer to the
        sequential greedy order, more rounds).

    Returns
    -------
    Decimation

    Examples
    --------
    >>> from facedrive.datasets import load_face_model, decimate_face_model
    >>> d = decimate_face_model(load_face_model(), 620)  # doctest: +SKIP
    >>> d.model.n_vertices  # doctest: +SKIP
    620
    """
    params = _validated_params(dict(motion_gain=motion_gain, geometry_weight=geometry_weight,
                                    boundary_weight=boundary_weight, min_loop=min_loop,
                                    max_normal_turn_deg=max_normal_turn_deg, min_angle_deg=min_angle_deg,
                                    batch_quantile=batch_quantile))
    n_full = model.n_vertices
    if not isinstance(n_vertices, (int, np.integer)) or not 3 < n_vertices <= n_full:
        raise FaceDriveError(f"n_vertices: expected an integer in 4..{n_full}, got {n_vertices!r}")
    start = time.perf_counter()
    [(kept, faces)] = _decimate(model, [int(n_vertices)], params)
    seconds = time.perf_counter() - start
    return _assemble(model, kept, faces, "custom", seconds)


# ----------------------------------------------------------------------------- caching


_LEVELS = ("dense", "mediate", "sparse")


def _cached_decimation(full: FaceModel, name: str, cache_dir) -> Decimation:
    """The named resolution; all three come from one collapse sequence, cached in one file."""
    params = dict(_DEFAULTS)
    targets = [RESOLUTIONS[level] for level in _LEVELS]
    key = _cache_key(full, targets, params)
    folder = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    path = folder / f"ict-resolutions-{key[:16]}.npz"
    levels = _read_cache(path, full, key) if path.exists() else None
    if levels is None:
        start = time.perf_counter()
        results = _decimate(full, targets, params)
        seconds = time.perf_counter() - start
        levels = {level: (kept, faces, seconds) for level, (kept, faces) in zip(_LEVELS, results)}
        _write_cache(path, levels, key, params)
    kept, faces, seconds = levels[name]
    return _assemble(full, kept, faces, name, seconds)


def _write_cache(path: Path, levels: dict, key: str, params: dict) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FaceDriveError(f"cache_dir: cannot create {path.parent} ({exc})") from None
    arrays = {"key": np.array(key), "params": np.array(json.dumps(params, sort_keys=True))}
    for level, (kept, faces, seconds) in levels.items():
        arrays[f"{level}_full_vertices"] = kept
        arrays[f"{level}_faces"] = faces
        arrays[f"{level}_build_seconds"] = np.float64(seconds)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)

    atomic_write(path, write)


def _cache_key(full: FaceModel, targets, params: dict) -> str:
    digest = hashlib.sha256()
    digest.update(f"{_ALGORITHM}|{list(targets)}|{json.dumps(params, sort_keys=True)}".encode())
    # the decimation reads the neutral, the polygons, the blendshapes and the landmarks
    for array in (full.neutral, full.faces, full.expressions, full.landmarks):
        a = np.ascontiguousarray(array)
        digest.update(f"{a.dtype}{a.shape}".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def _read_cache(path: Path, full: FaceModel, key: str):
    """{level: (kept, faces, seconds)} from the cache, or None if stale or damaged."""
    n = full.n_vertices
    levels = {}
    try:
        with np.load(path) as d:
            if str(d["key"]) != key:
                return None
            for level in _LEVELS:
                kept = d[f"{level}_full_vertices"].astype(np.int64)
                faces = d[f"{level}_faces"].astype(np.int64)
                seconds = float(d[f"{level}_build_seconds"])
                if (kept.ndim != 1 or len(kept) != RESOLUTIONS[level] or faces.ndim != 2
                        or faces.shape[1] != 3 or kept.min() < 0 or kept.max() >= n
                        or faces.min() < 0 or faces.max() >= len(kept)):
                    return None
                levels[level] = (kept, faces, seconds)
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
        return None  # a damaged cache file is rebuilt
    return levels


def _assemble(full: FaceModel, kept: np.ndarray, faces: np.ndarray, name: str, seconds: float) -> Decimation:
    inverse = np.full(full.n_vertices, -1, dtype=np.int64)
    inverse[kept] = np.arange(len(kept))
    model = FaceModel(
        neutral=full.neutral[kept],
        faces=faces,
        identities=full.identities[:, kept],
        expressions=full.expressions[:, kept],
        expression_names=full.expression_names,
        landmarks=inverse[full.landmarks],
    )
    return Decimation(model, kept, name, float(seconds), full.n_vertices)


def _validated_params(params: dict) -> dict:
    for name in ("motion_gain", "geometry_weight", "boundary_weight"):
        if not np.isfinite(params[name]) or params[name] < 0:
            raise FaceDriveError(f"{name}: expected a finite number >= 0, got {params[name]!r}")
    if not isinstance(params["min_loop"], (int, np.integer)) or params["min_loop"] < 3:
        raise FaceDriveError(f"min_loop: expected an integer >= 3, got {params['min_loop']!r}")
    if not 0 < params["max_normal_turn_deg"] < 180:
        raise FaceDriveError(f"max_normal_turn_deg: expected 0 < angle < 180, got {params['max_normal_turn_deg']!r}")
    if not 0 <= params["min_angle_deg"] < 60:
        raise FaceDriveError(f"min_angle_deg: expected 0 <= angle < 60, got {params['min_angle_deg']!r}")
    if not 0 < params["batch_quantile"] <= 1:
        raise FaceDriveError(f"batch_quantile: expected 0 < q <= 1, got {params['batch_quantile']!r}")
    return params


# ----------------------------------------------------------------------------- decimation


def _decimate(model: FaceModel, targets, params: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """One sequence of half-edge collapses, read off at each target vertex count.

    Returns ``[(kept (n,), faces (F, 3)), ...]`` in the order of ``targets``; a coarser
    result is a decimation of every finer one, so its vertices are a subset of theirs.
    """
    points = np.asarray(model.neutral, dtype=np.float64)
    tris = triangulate(model.faces)
    n = len(points)
    protected = np.zeros(n, dtype=bool)
    protected[model.landmarks] = True
    importance = 1.0 + params["motion_gain"] * _motion(model.expressions)

    quadric, quadric_weight = _initial_quadrics(points, tris, params["boundary_weight"])
    normals0 = _vertex_normals(points, tris)
    alive = np.zeros(n, dtype=bool)
    alive[tris.ravel()] = True
    cos_turn = np.cos(np.radians(params["max_normal_turn_deg"]))
    min_angle = np.radians(params["min_angle_deg"])
    n_alive = int(alive.sum())
    snapshots: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for n_target in sorted(set(int(t) for t in targets), reverse=True):
        while n_alive > n_target:
            step = _collapse_round(points, tris, n, protected, importance, quadric, quadric_weight,
                                   normals0, cos_turn, min_angle, params, n_alive - n_target)
            if step is None:
                raise FaceDriveError(
                    f"decimation stopped at {n_alive} vertices, above the requested {n_target}: "
                    "no valid collapse is left (lower min_angle_deg or min_loop)"
                )
            r_sel, k_sel = step
            remap = np.arange(n)
            remap[r_sel] = k_sel
            tris = remap[tris]
            tris = tris[(tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])]
            quadric[k_sel] += quadric[r_sel]
            quadric_weight[k_sel] += quadric_weight[r_sel]
            alive[r_sel] = False
            n_alive -= len(r_sel)
        kept = np.flatnonzero(alive)
        inverse = np.full(n, -1, dtype=np.int64)
        inverse[kept] = np.arange(len(kept))
        snapshots[n_target] = (kept.astype(np.int64), inverse[tris])
    return [snapshots[int(t)] for t in targets]


def _collapse_round(points, tris, n, protected, importance, quadric, quadric_weight, normals0,
                    cos_turn, min_angle, params, need):
    """Vertex-disjoint collapses (deleted (c,), kept (c,)) to apply now, or None if none is valid."""
    edges, boundary_edge = _edges_with_multiplicity(tris, n)
    on_boundary = np.zeros(n, dtype=bool)
    on_boundary[edges[boundary_edge].ravel()] = True
    loop_size = _boundary_loop_sizes(edges[boundary_edge], n)
    adjacency = _adjacency(edges, n)
    common = np.asarray(adjacency[edges[:, 0]].multiply(adjacency[edges[:, 1]]).sum(axis=1)).ravel()

    # every edge in both directions: delete `r`, keep `k`
    n_edges = len(edges)
    e = np.concatenate([np.arange(n_edges), np.arange(n_edges)])
    r = np.concatenate([edges[:, 0], edges[:, 1]])
    k = np.concatenate([edges[:, 1], edges[:, 0]])
    is_bnd = boundary_edge[e]
    allowed = ~protected[r]
    # a boundary vertex may only slide along its own loop, never into the interior
    allowed &= np.where(is_bnd, loop_size[r] > params["min_loop"], ~on_boundary[r])
    allowed &= common[e] == np.where(is_bnd, 1, 2)  # link condition: the mesh stays manifold
    e, r, k = e[allowed], r[allowed], k[allowed]
    if len(e) == 0:
        return None
    cost = _collapse_cost(points, quadric, quadric_weight, importance, r, k, params["geometry_weight"])
    order = np.argsort(cost, kind="stable")
    quantile = params["batch_quantile"]
    while True:
        # only the cheapest candidates compete in a round; widen if none of them is valid
        n_try = max(1, int(np.ceil(quantile * len(order))))
        trial = order[:n_try]
        trial = trial[_collapse_is_valid(points, tris, n, r[trial], k[trial], normals0, cos_turn, min_angle)]
        if len(trial) or n_try == len(order):
            break
        quantile = min(1.0, quantile * 4)
    if len(trial) == 0:
        return None
    chosen = trial[_independent_collapses(edges, e[trial], n, need)]
    return r[chosen], k[chosen]


def _motion(expressions: np.ndarray) -> np.ndarray:
    """Per-vertex RMS displacement over the blendshapes, scaled to [0, 1] (95th percentile)."""
    e = np.asarray(expressions, dtype=np.float64)
    if e.shape[0] == 0:
        return np.zeros(e.shape[1])
    rms = np.sqrt((e**2).sum(axis=2).mean(axis=0))
    scale = np.percentile(rms, 95)
    return np.clip(rms / scale, 0.0, 1.0) if scale > 0 else np.zeros_like(rms)


def _edges_with_multiplicity(tris: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Unique sorted edges (E, 2) and whether each lies on one triangle only (boundary)."""
    half = tris[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    lo, hi = half.min(axis=1), half.max(axis=1)
    key, counts = np.unique(lo * n + hi, return_counts=True)
    return np.stack([key // n, key % n], axis=1), counts == 1


def _boundary_loop_sizes(boundary_edges: np.ndarray, n: int) -> np.ndarray:
    graph = sp.coo_matrix((np.ones(len(boundary_edges)), (boundary_edges[:, 0], boundary_edges[:, 1])), shape=(n, n))
    _, labels = sp.csgraph.connected_components(graph, directed=False)
    return np.bincount(labels)[labels]


def _adjacency(edges: np.ndarray, n: int) -> sp.csr_matrix:
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))


def _triangle_frames(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cross products (T, 3) and smallest angle (T,) of triangles given as (T, 3, 3)."""
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    cross = np.cross(b - a, c - a)
    sides = [b - a, c - b, a - c]
    lengths = [np.linalg.norm(s, axis=1) for s in sides]
    angles = []
    for i in range(3):
        u, v = sides[i], -sides[i - 1]
        denom = np.maximum(lengths[i] * lengths[i - 1], 1e-300)
        angles.append(np.arccos(np.clip((u * v).sum(axis=1) / denom, -1.0, 1.0)))
    return cross, np.min(angles, axis=0)


def _vertex_normals(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    cross, _ = _triangle_frames(points[tris])
    normals = np.zeros_like(points)
    for j in range(3):
        np.add.at(normals, tris[:, j], cross)  # area-weighted
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return normals / np.maximum(length, 1e-300)


def _initial_quadrics(points: np.ndarray, tris: np.ndarray, boundary_weight: float):
    """Area-weighted plane quadrics (N, 4, 4) plus planes along the boundary, and weights (N,)."""
    n = len(points)
    cross, _ = _triangle_frames(points[tris])
    area2 = np.linalg.norm(cross, axis=1)
    normal = cross / np.maximum(area2, 1e-300)[:, None]
    plane = np.concatenate([normal, -(normal * points[tris[:, 0]]).sum(axis=1, keepdims=True)], axis=1)
    tri_q = 0.5 * area2[:, None, None] * plane[:, :, None] * plane[:, None, :]
    quadric = np.zeros((n, 4, 4))
    weight = np.zeros(n)
    for j in range(3):
        np.add.at(quadric, tris[:, j], tri_q)
        np.add.at(weight, tris[:, j], 0.5 * area2)
    # planes through each boundary edge, perpendicular to its triangle, keep openings in shape
    half = tris[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    lo, hi = half.min(axis=1), half.max(axis=1)
    _, inverse, counts = np.unique(lo * n + hi, return_inverse=True, return_counts=True)
    bnd = np.flatnonzero(counts[inverse] == 1)
    if len(bnd):
        u, v = half[bnd, 0], half[bnd, 1]
        edge = points[v] - points[u]
        m = np.cross(edge, normal[bnd // 3])
        m /= np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-300)
        bplane = np.concatenate([m, -(m * points[u]).sum(axis=1, keepdims=True)], axis=1)
        w = boundary_weight * (edge**2).sum(axis=1)
        bq = w[:, None, None] * bplane[:, :, None] * bplane[:, None, :]
        for end in (u, v):
            np.add.at(quadric, end, bq)
            np.add.at(weight, end, w)
    return quadric, weight


def _collapse_cost(points, quadric, quadric_weight, importance, r, k, geometry_weight):
    """(edge length + RMS distance of the kept vertex to the merged planes) * importance."""
    p = np.concatenate([points[k], np.ones((len(k), 1))], axis=1)
    q = quadric[r] + quadric[k]
    error = np.maximum(np.einsum("ci,cij,cj->c", p, q, p), 0.0)
    distance = np.sqrt(error / np.maximum(quadric_weight[r] + quadric_weight[k], 1e-300))
    length = np.linalg.norm(points[r] - points[k], axis=1)
    return (length + geometry_weight * distance) * 0.5 * (importance[r] + importance[k])


def _collapse_is_valid(points, tris, n, r, k, normals0, cos_turn, min_angle) -> np.ndarray:
    """For each candidate (delete r, keep k): no moved triangle flips, folds or thins out."""
    corner_vertex = tris.ravel()
    order = np.argsort(corner_vertex, kind="stable")
    degree = np.bincount(corner_vertex, minlength=n)
    start = np.cumsum(degree) - degree
    # gather every triangle around each deleted vertex (ragged, flattened)
    count = degree[r]
    owner = np.repeat(np.arange(len(r)), count)
    offset = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    corner = order[start[r][owner] + offset]
    tri, slot = corner // 3, corner % 3
    old = tris[tri]
    keep = k[owner]
    moved = ~(old == keep[:, None]).any(axis=1)  # triangles holding k vanish
    old, keep, slot, owner = old[moved], keep[moved], slot[moved], owner[moved]
    new = old.copy()
    new[np.arange(len(new)), slot] = keep
    old_cross, old_angle = _triangle_frames(points[old])
    new_cross, new_angle = _triangle_frames(points[new])
    old_len = np.linalg.norm(old_cross, axis=1)
    new_len = np.linalg.norm(new_cross, axis=1)
    scale = np.maximum(old_len, 1e-300)
    degenerate = new_len <= 1e-12 * np.maximum(scale, 1.0)
    new_unit = new_cross / np.maximum(new_len, 1e-300)[:, None]
    turned = (old_cross * new_unit).sum(axis=1) < cos_turn * scale
    # against the original surface too, so that small turns cannot add up to a fold
    against_surface = (np.einsum("ti,tvi->tv", new_unit, normals0[new]) <= 0.0).any(axis=1)
    thin = new_angle < np.minimum(min_angle, old_angle)
    bad = degenerate | turned | against_surface | thin
    return np.bincount(owner[bad], minlength=len(r)) == 0


def _independent_collapses(edges: np.ndarray, cand_edge: np.ndarray, n: int, need: int) -> np.ndarray:
    """Positions (into the candidate list, sorted by cost) of collapses to apply together.

    A candidate is taken when it is the cheapest of the candidates touching any vertex
    within one ring of its two ends; two taken edges are then at least two edges apart, so
    they touch disjoint triangles and their checks stay valid when both are collapsed.
    After each pass the one-rings of the taken edges are locked and the remaining
    candidates compete again (Luby-style), so one round collapses many edges.
    """
    big = np.iinfo(np.int64).max
    # candidates come sorted by cost; the first per edge is that edge's best direction
    _, first = np.unique(cand_edge, return_index=True)
    first.sort()
    cand = cand_edge[first]
    a, b = edges[:, 0], edges[:, 1]
    locked = np.zeros(n, dtype=bool)
    taken: list[np.ndarray] = []
    n_taken = 0
    for _ in range(8):
        free = ~locked[a[cand]] & ~locked[b[cand]]
        cand, first = cand[free], first[free]
        if len(cand) == 0 or n_taken >= need:
            break
        rank = np.full(len(edges), big)
        rank[cand] = np.arange(len(cand))
        ring1 = np.full(n, big)
        np.minimum.at(ring1, a, rank)
        np.minimum.at(ring1, b, rank)
        ring2 = ring1.copy()
        np.minimum.at(ring2, a, ring1[b])
        np.minimum.at(ring2, b, ring1[a])
        own = rank[cand]
        is_min = (own == ring2[a[cand]]) & (own == ring2[b[cand]])
        pick = first[is_min][: need - n_taken]
        taken.append(pick)
        n_taken += len(pick)
        ends = np.zeros(n, dtype=bool)
        ends[a[cand_edge[pick]]] = True
        ends[b[cand_edge[pick]]] = True
        locked |= ends
        locked[a[ends[b]]] = True
        locked[b[ends[a]]] = True
    out = np.concatenate(taken) if taken else np.empty(0, dtype=np.int64)
    return np.sort(out)


# ----------------------------------------------------------------------------- checks


def check_triangle_mesh(vertices: np.ndarray, faces: np.ndarray) -> dict:
    """Topology and quality figures of a triangle mesh.

    Parameters
    ----------
    vertices : (N, 3) float array
    faces : (F, 3) int array

    Returns
    -------
    dict
        ``components`` (int), ``edge_manifold`` and ``vertex_manifold`` (bool),
        ``boundary_loops`` (list of loop lengths, longest first), ``min_area`` (float),
        ``min_angle_deg`` (float), ``unused_vertices`` (int), ``duplicate_faces`` (int).

    Examples
    --------
    >>> import numpy as np
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> check_triangle_mesh(v, np.array([[0, 1, 2]]))["boundary_loops"]
    [3]
    """
    import igl

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise FaceDriveError(f"faces: expected triangles of shape (F, 3), got {f.shape}")
    cross, angle = _triangle_frames(v[f])
    n_comp, _ = connected_components(len(v), f)
    loops = sorted((len(loop) for loop in igl.boundary_loop_all(f)), reverse=True)
    srt = np.sort(f, axis=1)
    return {
        "components": int(n_comp),
        "edge_manifold": bool(igl.is_edge_manifold(f)[0]),
        "vertex_manifold": bool(np.all(igl.is_vertex_manifold(f))),
        "boundary_loops": loops,
        "min_area": float(0.5 * np.linalg.norm(cross, axis=1).min()),
        "min_angle_deg": float(np.degrees(angle.min())),
        "unused_vertices": int(len(v) - len(np.unique(f))),
        "duplicate_faces": int(len(f) - len(np.unique(srt, axis=0))),
    }
