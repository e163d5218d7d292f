"""Stage 4: the global alignment matrix ``L = sum_i S_i L_i S_i^T`` (method.md, eq. 12-14).

Each local matrix is added into the rows and columns of its patch's vertices. The sum is
assembled in one COO -> CSR conversion (duplicates summed), so the whole stage costs one
batched local computation per patch size and one sparse conversion.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .errors import FaceDriveError, one_of
from .local_matrices import lle_patch_matrices, ltsa_patch_matrices
from .patches import PATCH_KINDS, Patches, as_patches, make_patches

__all__ = ["alignment_matrix", "METHODS"]

#: Local patch models: ``"lle"`` (eq. 21-24) and ``"ltsa"`` (eq. 25-30).
METHODS = ("lle", "ltsa")


def alignment_matrix(vertices, patches, method: str = "ltsa", *, dim: int = 2, reg: float = 1e-3,
                     faces=None, k: int = 2) -> sp.csr_matrix:
    """Assemble the global alignment matrix L (eq. 12-14).

    Parameters
    ----------
    vertices : (N, 3) array or Mesh
        Source face positions X_s.
    patches : Patches, sequence of index arrays, or str
        The local patches, centre first: a :func:`facedrive.make_patches` result, a list of
        index arrays, or a patch kind (``"one-ring"``, ``"face-ring"``, ``"k-ring"``) that
        needs ``faces`` (or a Mesh for ``vertices``).
    method : {"lle", "ltsa"}
        Local model: LLE reconstruction weights (eq. 24) or the LTSA tangent projector (eq. 30).
    dim : {1, 2, 3}
        LTSA intrinsic dimension d (ignored by LLE).
    reg : float
        LLE Gram regulariser relative to its trace (ignored by LTSA).
    faces : (F, K) int array, optional
        Polygons, only needed when ``patches`` names a kind and ``vertices`` is an array.
    k : int
        Ring radius when ``patches="k-ring"``.

    Returns
    -------
    (N, N) scipy.sparse.csr_matrix
        Symmetric positive semi-definite; its null space holds the constants on every
        connected component (and, for LTSA with dim=3, every affine map of the source).

    Examples
    --------
    >>> import facedrive as fd
    >>> from facedrive.datasets import load_face_model
    >>> mesh = load_face_model().mesh()
    >>> L = fd.alignment_matrix(mesh.vertices, fd.make_patches(mesh), method="ltsa", dim=2)
    >>> L.shape
    (11248, 11248)
    """
    from .mesh import Mesh

    if isinstance(vertices, Mesh):
        mesh, x = vertices, vertices.vertices
    else:
        mesh = None
        x = np.asarray(vertices, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise FaceDriveError(f"vertices: expected shape (N, 3), got {x.shape}")
    if not np.isfinite(x).all():
        raise FaceDriveError("vertices: NaN or infinite coordinates")
    one_of(method, METHODS, "method")
    if isinstance(patches, str):
        one_of(patches, PATCH_KINDS, "patches")
        patches = make_patches(mesh if mesh is not None else x, patches, k=k, faces=faces)
    p: Patches = as_patches(patches, x.shape[0])
    n = x.shape[0]
    plan = _assembly_plan(p, n)
    vals = []
    for _size, idx in plan.groups:
        coords = x[idx]
        local = lle_patch_matrices(coords, reg=reg) if method == "lle" else ltsa_patch_matrices(coords, dim=dim)
        vals.append(local.ravel())
    data = np.bincount(plan.slot, weights=np.concatenate(vals), minlength=len(plan.indices)) if vals else \
        np.zeros(len(plan.indices))
    return sp.csr_matrix((data, plan.indices, plan.indptr), shape=(n, n))


class _AssemblyPlan:
    """Where each entry of each local matrix lands in the CSR data of L (eq. 12-14).

    It depends on the patches only, never on coordinates, so it is computed once per
    :class:`Patches` object and reused for every source face with that connectivity.
    """

    def __init__(self, p: Patches, n: int):
        self.groups = [(size, idx) for size, idx in p.groups() if size >= 2]  # a lone vertex aligns with nothing
        keys = [(np.repeat(idx, size, axis=1) * n + np.tile(idx, (1, size))).ravel() for size, idx in self.groups]
        if keys:
            uniq, self.slot = np.unique(np.concatenate(keys), return_inverse=True)
        else:
            uniq, self.slot = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        self.indices = (uniq % n).astype(np.int32 if n < 2**31 else np.int64)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(uniq // n, minlength=n))])


def _assembly_plan(p: Patches, n: int) -> _AssemblyPlan:
    cache = p.__dict__.setdefault("_assembly_plans", {})
    if n not in cache:
        cache[n] = _AssemblyPlan(p, n)
    return cache[n]
