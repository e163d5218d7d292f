"""Film-resolution heads: the ICT skin subdivided with libigl, with exact ground truth.

The quads of the skin are split into triangles and refined by ``igl.upsample`` (midpoint
subdivision: the original vertices stay first and unmoved, each new vertex is the midpoint
of an edge). Midpoint subdivision is linear, so it is one sparse matrix ``S`` (N_fine x
11,248, at most ``2**levels`` entries a row): any face of the model (a source, a target
with an expression) is lifted exactly by ``S @ face``. The benchmark drives the fine head
with ground truth that is the same subdivision of the model's own expression, not an
interpolation of a driven result.

======  ========  ==============
levels  vertices  triangles
======  ========  ==============
0       11,248    22,288
1       44,786    89,152
2       178,726   356,608
3       714,062   1,426,432
======  ========  ==============

The subdivision (faces and ``S``) is cached under :func:`default_cache_dir` and never
shipped with the package.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..errors import FaceDriveError, non_negative_int
from ..files import atomic_write
from ..mesh import Mesh, triangulate
from .ict import FaceModel, load_face_model
from .resolutions import default_cache_dir

__all__ = ["SubdividedHead", "subdivided_head"]

_CACHE_VERSION = 1
_MAX_LEVELS = 4  # 2.9M vertices: beyond that the head no longer fits a workstation's memory


@dataclass(frozen=True)
class SubdividedHead:
    """The ICT skin refined ``levels`` times, and the linear map that refines any face.

    Attributes
    ----------
    model : FaceModel
        The coarse model every face is sampled from.
    faces : (F, 3) int64
        Triangles of the fine head.
    subdivision : (N_fine, N) scipy.sparse.csr_matrix
        ``S``: fine vertices from coarse ones (rows of the original vertices are the identity).
    levels : int
    """

    model: FaceModel
    faces: np.ndarray
    subdivision: sp.csr_matrix
    levels: int

    @property
    def n_vertices(self) -> int:
        """Vertices of the fine head."""
        return int(self.subdivision.shape[0])

    def lift(self, coarse_vertices) -> np.ndarray:
        """The fine head's vertices for a face of the coarse model, ``S @ X`` (N_fine, 3)."""
        x = np.asarray(coarse_vertices, dtype=np.float64)
        if x.shape != (self.subdivision.shape[1], 3):
            raise FaceDriveError(f"coarse_vertices: expected shape ({self.subdivision.shape[1]}, 3), got {x.shape}")
        return np.asarray(self.subdivision @ x)

    def mesh(self, coarse_vertices=None) -> Mesh:
        """A :class:`~facedrive.Mesh` of the fine head (default: the model's neutral)."""
        x = self.model.neutral if coarse_vertices is None else coarse_vertices
        return Mesh(self.lift(x), self.faces, source=f"ICT-FaceKit skin, {self.levels}x igl.upsample")


def subdivided_head(levels: int, *, model: FaceModel | None = None, cache_dir=None) -> SubdividedHead:
    """The ICT skin triangulated and subdivided ``levels`` times by ``igl.upsample``.

    Parameters
    ----------
    levels : int, 0..4
        Subdivision steps; each multiplies the vertex count by about 4.
    model : FaceModel, optional
        Default: the bundled skin (:func:`~facedrive.datasets.load_face_model`).
    cache_dir : str or Path, optional
        Where the subdivision is cached (default :func:`default_cache_dir`).

    Returns
    -------
    SubdividedHead

    Examples
    --------
    >>> import numpy as np, tempfile
    >>> from facedrive.datasets import load_face_model, sample_pair
    >>> head = subdivided_head(1, cache_dir=tempfile.mkdtemp())
    >>> head.n_vertices, head.faces.shape
    (44786, (89152, 3))
    >>> pair = sample_pair(head.model, seed=0)
    >>> fine = head.lift(pair.target)
    >>> bool(np.array_equal(fine[:11248], pair.target))   # original vertices stay first
    True
    """
    levels = non_negative_int(levels, "levels")
    if levels > _MAX_LEVELS:
        raise FaceDriveError(f"levels: at most {_MAX_LEVELS} subdivision steps, got {levels}")
    model = load_face_model() if model is None else model
    triangles = triangulate(model.faces)
    key = _cache_key(model, triangles, levels)
    path = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    path = path / "subdivided" / f"ict-skin-{levels}x-{key}.npz"
    cached = _read_cache(path)
    if cached is None:
        cached = _subdivide(model.neutral, triangles, levels)
        path.parent.mkdir(parents=True, exist_ok=True)
        faces, s = cached
        atomic_write(path, lambda tmp: np.savez(tmp, faces=faces, indptr=s.indptr, indices=s.indices, data=s.data,
                                                shape=np.array(s.shape)))
    faces, s = cached
    return SubdividedHead(model, faces, s, levels)


def _subdivide(neutral: np.ndarray, triangles: np.ndarray, levels: int) -> tuple[np.ndarray, sp.csr_matrix]:
    """igl.upsample ``levels`` times; recover each step's midpoint matrix and check it against igl's own output."""
    import igl

    n = neutral.shape[0]
    s = sp.identity(n, format="csr")
    x, faces = neutral, triangles
    for _ in range(levels):
        m = x.shape[0]
        # two extra columns i and i^2 come out as (i + j) / 2 and (i^2 + j^2) / 2 at the midpoint of edge (i, j),
        # which gives back i and j exactly: igl's own choice of new vertices, read off its output
        index = np.arange(m, dtype=np.float64)
        fine, fine_faces = igl.upsample(np.column_stack([x, index, index**2]), faces)
        mean, mean_square = fine[m:, 3], fine[m:, 4]
        gap = np.sqrt(np.maximum(4.0 * mean_square - 4.0 * mean**2, 0.0))
        lo = np.rint(mean - gap / 2).astype(np.int64)
        hi = np.rint(mean + gap / 2).astype(np.int64)
        k = len(lo)
        rows = np.concatenate([np.arange(m), np.repeat(np.arange(m, m + k), 2)])
        cols = np.concatenate([np.arange(m), np.column_stack([lo, hi]).ravel()])
        vals = np.concatenate([np.ones(m), np.full(2 * k, 0.5)])
        step = sp.csr_matrix((vals, (rows, cols)), shape=(m + k, m))
        x_step = step @ x
        if not np.allclose(x_step, fine[:, :3], rtol=0, atol=1e-9 * max(np.ptp(x), 1.0)):
            raise FaceDriveError("subdivision: igl.upsample did not produce edge midpoints")  # a libigl change
        s = (step @ s).tocsr()
        x, faces = x_step, np.asarray(fine_faces, dtype=np.int64)
    s.sort_indices()
    return faces, s


def _cache_key(model: FaceModel, triangles: np.ndarray, levels: int) -> str:
    digest = hashlib.sha256()
    digest.update(f"v{_CACHE_VERSION}-{levels}".encode())
    digest.update(np.ascontiguousarray(model.neutral).tobytes())
    digest.update(np.ascontiguousarray(triangles).tobytes())
    return digest.hexdigest()[:12]


def _read_cache(path: Path):
    if not path.exists():
        return None
    try:
        with np.load(path) as d:
            s = sp.csr_matrix((d["data"], d["indices"], d["indptr"]), shape=tuple(int(v) for v in d["shape"]))
            return d["faces"].astype(np.int64), s
    except (OSError, KeyError, ValueError):
        return None  # a damaged cache is rebuilt, never trusted
