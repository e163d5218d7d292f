"""Stage 2: local patches from mesh connectivity (method.md, "Local patches").

The patch of vertex i is ``X_i = [x_i, x_i1, ..., x_ik]``: the vertex itself first, then its
neighbours taken from the mesh's connectivity, not from a nearest-neighbour search. Three
readings of "neighbour" are offered, because which works best is a question to measure:

``one-ring``
    vertices joined to x_i by a polygon side (the paper's "connected by edges"); on a
    regular quad grid that is 4 neighbours.
``face-ring``
    every vertex that shares a polygon with x_i (8 on a regular quad grid, the same as
    one-ring on a triangle mesh).
``k-ring``
    every vertex within k polygon sides (k >= 2).

Patches are held in one flat, CSR-like array (:class:`Patches`) so that later stages can
group them by size and work on whole groups at once.
"""

from __future__ import annotations

import sys
import types
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import FaceDriveError, one_of, positive_int
from .mesh import Mesh, as_mesh, edges

__all__ = ["Patches", "make_patches", "patches", "one_ring_patches", "face_ring_patches", "k_ring_patches",
           "as_patches", "PATCH_KINDS"]

PATCH_KINDS = ("one-ring", "face-ring", "k-ring")


@dataclass(frozen=True)
class Patches:
    """Variable-size vertex patches, each with its centre first.

    Attributes
    ----------
    indptr : (P+1,) int64
        Patch p is ``indices[indptr[p]:indptr[p+1]]``.
    indices : (nnz,) int64
        Vertex indices; the first entry of each patch is its centre.
    kind : str
        How the patches were made (``"one-ring"``, ``"face-ring"``, ``"k-ring"``, ``"explicit"``).

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> quad = fd.Mesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.]]), np.array([[0, 1, 2, 3]]))
    >>> fd.make_patches(quad, kind="one-ring")[0]
    array([0, 1, 3])
    >>> fd.make_patches(quad, kind="face-ring")[0]
    array([0, 1, 2, 3])
    """

    indptr: np.ndarray
    indices: np.ndarray
    kind: str = "explicit"

    def __len__(self) -> int:
        return len(self.indptr) - 1

    def __getitem__(self, p: int) -> np.ndarray:
        return self.indices[self.indptr[p] : self.indptr[p + 1]]

    def __iter__(self):
        for p in range(len(self)):
            yield self[p]

    @property
    def sizes(self) -> np.ndarray:
        """Number of vertices in each patch (centre included), shape (P,)."""
        return np.diff(self.indptr)

    @property
    def centres(self) -> np.ndarray:
        """The centre vertex of each patch, shape (P,)."""
        return self.indices[self.indptr[:-1]]

    def groups(self):
        """Yield ``(size, (B, size) index array)`` for the patches of each distinct size.

        This is what makes the local stage vectorised: one batched SVD or solve per size.
        """
        sizes = self.sizes
        for size in np.unique(sizes):
            rows = np.flatnonzero(sizes == size)
            starts = self.indptr[rows]
            yield int(size), self.indices[starts[:, None] + np.arange(size)[None, :]]


def _patches_from_adjacency(adjacency: sp.spmatrix, kind: str) -> Patches:
    """Patches whose centre is each vertex, neighbours = the adjacency row, sorted."""
    adj = sp.csr_matrix(adjacency, dtype=bool)
    adj.setdiag(False)
    adj.eliminate_zeros()
    adj.sort_indices()
    n = adj.shape[0]
    counts = np.diff(adj.indptr) + 1
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    indices = np.empty(indptr[-1], dtype=np.int64)
    indices[indptr[:-1]] = np.arange(n)
    # neighbour slots: every position that is not the first of its patch
    is_centre = np.zeros(indptr[-1], dtype=bool)
    is_centre[indptr[:-1]] = True
    indices[~is_centre] = adj.indices
    return Patches(indptr, indices, kind)


def _edge_adjacency(mesh: Mesh) -> sp.csr_matrix:
    e = edges(mesh.faces)
    n = mesh.n_vertices
    a = sp.coo_matrix((np.ones(len(e), dtype=bool), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return a + a.T


def one_ring_patches(mesh: Mesh) -> Patches:
    """Patches of edge neighbours (vertices joined by a polygon side).

    Parameters
    ----------
    mesh : Mesh with N vertices

    Returns
    -------
    Patches with N patches, patch i = [i, sorted edge neighbours of i]
    """
    return _patches_from_adjacency(_edge_adjacency(mesh), "one-ring")


def face_ring_patches(mesh: Mesh) -> Patches:
    """Patches of every vertex that shares a polygon with the centre.

    Parameters
    ----------
    mesh : Mesh with N vertices

    Returns
    -------
    Patches with N patches, patch i = [i, sorted polygon neighbours of i]
    """
    f = mesh.faces
    k = f.shape[1]
    a = np.repeat(f, k, axis=1).ravel()
    b = np.tile(f, (1, k)).ravel()
    keep = (a >= 0) & (b >= 0) & (a != b)
    n = mesh.n_vertices
    adj = sp.coo_matrix((np.ones(int(keep.sum()), dtype=bool), (a[keep], b[keep])), shape=(n, n))
    return _patches_from_adjacency(adj, "face-ring")


def k_ring_patches(mesh: Mesh, k: int = 2) -> Patches:
    """Patches of every vertex within ``k`` polygon sides of the centre.

    Parameters
    ----------
    mesh : Mesh with N vertices
    k : int, >= 1
        Ring radius; ``k=1`` is the one-ring.
    """
    k = positive_int(k, "k (the ring radius)")  # True is refused, not read as a one-ring
    step = _edge_adjacency(mesh).astype(np.int8) + sp.identity(mesh.n_vertices, dtype=np.int8, format="csr")
    reach = step.copy()
    for _ in range(int(k) - 1):
        reach = (reach @ step).astype(bool).astype(np.int8)
    return _patches_from_adjacency(reach, f"{k}-ring" if k != 1 else "one-ring")


def make_patches(mesh, kind: str = "face-ring", *, k: int = 2, faces=None) -> Patches:
    """Local patches of a mesh from its connectivity.

    Parameters
    ----------
    mesh : Mesh or (N, 3) array
        The source face (an array needs ``faces``).
    kind : {"one-ring", "face-ring", "k-ring"}
        Which vertices count as neighbours; see the module docstring.
    k : int
        Ring radius for ``kind="k-ring"`` (k >= 2).
    faces : (F, K) int array, optional
        Polygons, when ``mesh`` is a vertex array.

    Returns
    -------
    Patches
        One patch per vertex, centre first. A vertex used by no polygon gets the patch
        ``[i]`` alone, which contributes nothing to the alignment.

    Examples
    --------
    >>> import facedrive as fd
    >>> from facedrive.datasets import load_face_model
    >>> P = fd.make_patches(load_face_model().mesh(), kind="face-ring")
    >>> len(P), int(P.sizes.max())
    (11248, 11)
    """
    mesh = as_mesh(mesh, faces)
    one_of(kind, PATCH_KINDS, "kind")
    if kind == "one-ring":
        return one_ring_patches(mesh)
    if kind == "k-ring":
        return k_ring_patches(mesh, positive_int(k, "k", minimum=2))
    return face_ring_patches(mesh)


def as_patches(spec, n_vertices: int) -> Patches:
    """Accept a :class:`Patches` or a sequence of index arrays (centre first) and validate it.

    Parameters
    ----------
    spec : Patches or sequence of (k_i+1,) int arrays
    n_vertices : int
        Every index must lie in ``0..n_vertices-1``.
    """
    if isinstance(spec, Patches):
        p = spec
    elif isinstance(spec, Sequence) and not isinstance(spec, (str, bytes)):
        try:
            arrays = [np.asarray(x).reshape(-1) for x in spec]
        except (TypeError, ValueError):
            raise FaceDriveError("patches: expected a sequence of index arrays") from None
        if not arrays:
            raise FaceDriveError("patches: the sequence of patches is empty")
        for i, a in enumerate(arrays):
            if a.size == 0:
                raise FaceDriveError(f"patches: patch {i} is empty (it needs its centre first)")
            if not np.issubdtype(a.dtype, np.integer):
                raise FaceDriveError(f"patches: patch {i} holds non-integer indices")
            if len(np.unique(a)) != len(a):
                raise FaceDriveError(f"patches: patch {i} repeats a vertex")
        sizes = np.array([len(a) for a in arrays])
        p = Patches(np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
                    np.concatenate(arrays).astype(np.int64), "explicit")
    else:
        raise FaceDriveError(
            "patches: expected a patch kind, a facedrive.Patches or a sequence of index arrays, got "
            f"{type(spec).__name__}"
        )
    if p.indices.size and (p.indices.min() < 0 or p.indices.max() >= n_vertices):
        raise FaceDriveError(
            f"patches: vertex indices must lie in 0..{n_vertices - 1}, "
            f"found {int(p.indices.min())}..{int(p.indices.max())}"
        )
    return p


def patches(mesh, kind: str = "face-ring", *, k: int = 2, faces=None) -> Patches:
    """Deprecated alias of :func:`make_patches` (the name shadowed the module ``facedrive.patches``)."""
    warnings.warn("facedrive.patches(...) is deprecated; use facedrive.make_patches(...)", DeprecationWarning,
                  stacklevel=2)
    return make_patches(mesh, kind, k=k, faces=faces)


class _CallableModule(types.ModuleType):
    # ``fd.patches`` is this module (so ``import facedrive.patches`` works); calling it is the deprecated function
    def __call__(self, *args, **kwargs):
        warnings.warn("facedrive.patches(...) is deprecated; use facedrive.make_patches(...)", DeprecationWarning,
                      stacklevel=2)
        return make_patches(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
