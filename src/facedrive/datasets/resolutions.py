"""The ICT face model at the three resolutions of the paper: sparse, mediate and dense.

The paper (section 4) tests on a *sparse* face of 620 vertices, a *mediate* face of 3,220
and a *dense* face of 6,174. Here all three are derived from the bundled 11,248-vertex ICT
skin surface (:func:`~facedrive.datasets.load_face_model`) by edge-collapse decimation, so
that every face of the model -- neutral, each identity mode, each expression blendshape --
exists at every resolution and a low-resolution face is exactly the full face seen at fewer
vertices.

How the decimation works: :mod:`facedrive.datasets.decimation`.

Results are cached on disk (``$FACEDRIVE_CACHE`` or ``~/.cache/facedrive``) as an ``.npz``
file keyed by a hash of the input arrays and the parameters.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..errors import FaceDriveError, one_of
from ..files import OutputBusy, atomic_write
from ..mesh import connected_components
from .decimation import collapse_edges, triangle_frames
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
    one_of(name, RESOLUTIONS, "resolution")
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
    [(kept, faces)] = collapse_edges(model, [int(n_vertices)], params)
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
        results = collapse_edges(full, targets, params)
        seconds = time.perf_counter() - start
        levels = {level: (kept, faces, seconds) for level, (kept, faces) in zip(_LEVELS, results, strict=True)}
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

    # another process writing the same cache (same key, same content) is left to finish it
    with contextlib.suppress(OutputBusy):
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
    cross, angle = triangle_frames(v[f])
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
