"""Laplacian surface editing with linearised per-vertex similarity transforms (Sorkine et al. 2004).

Sorkine, Cohen-Or, Lipman, Alexa, Roessl and Seidel, "Laplacian surface editing" (SGP
2004), section 3: the deformed positions V' minimise

    E(V') = sum_i || T_i(V') delta_i - L(V')_i ||^2  +  weight * sum_{j in markers} || v'_j - u_j ||^2

where ``delta = L V`` are the source's Laplacian coordinates and ``T_i`` is the similarity
transform, linearised as ``T_i = s_i I + [h_i]_x`` (plus a translation), that best maps the
source ring of i (i and its neighbours) onto the deformed ring. The fit is linear in V':
with ``p_j`` the source ring points about their centroid,

    s_i = sum_j p_j . v'_j / sum_j |p_j|^2,
    h_i = J_i^-1 sum_j p_j x v'_j,      J_i = sum_j (|p_j|^2 I - p_j p_j^T),

so ``T_i(V') delta_i = sum_j B_ij v'_j`` with
``B_ij = delta_i p_j^T / sum|p|^2 - [delta_i]_x J_i^-1 [p_j]_x`` (3 x 3 blocks) and the
whole energy is one linear least-squares problem in the 3N coordinates, ``||M V'||^2``
with ``M = L (x) I_3 - B``. The source itself has ``M V = 0`` (s = 1, h = 0), so the
system is solved for the displacement ``V' - V``: labels equal to the source give the
source exactly. The normal-equations matrix depends on the mesh, the markers and the
weight only; it is factored once (:class:`facedrive.factor.Factor`, CHOLMOD where it is
installed) and a batch of frames is one multi-right-hand-side back-substitution.

Markers on surface points (:class:`facedrive.SurfacePoints`) enter the soft marker term
exactly, as ``weight * ||S V' - U||^2`` with S the points' corner-weight rows; the hard mode
fixes vertices only, so there a point fixes the corner with the largest weight, moved by
the marker's displacement.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import FaceDriveError, one_of, positive_number
from ..factor import Factor
from ..mesh import Mesh, edges
from ..surface_points import constraint_matrix
from ._common import _MarkerDriver, _require_connected_markers

__all__ = ["LaplacianDriver", "LAPLACIAN_WEIGHTS", "LAPLACIAN_CONSTRAINTS"]

#: Laplacian weightings accepted by :class:`LaplacianDriver`.
LAPLACIAN_WEIGHTS = ("uniform", "cotangent")
#: How :class:`LaplacianDriver` imposes the marker positions.
LAPLACIAN_CONSTRAINTS = ("soft", "hard")


class LaplacianDriver(_MarkerDriver):
    """Drive a mesh by Laplacian surface editing with linearised similarity transforms.

    Parameters
    ----------
    mesh : facedrive.Mesh or (N, 3) array
        The source mesh; every vertex on a polygon, every connected component holding a
        marker.
    markers : (m,) int array or SurfacePoints
        Vertex indices of the markers, or points on the surface (at least 3: they must
        pin the 7 linearised similarity degrees of freedom).
    faces : (F, K) int array, optional
        Polygons, when ``mesh`` is a vertex array.
    laplacian : {"uniform", "cotangent"}
        ``"uniform"`` (default, the weighting of Sorkine et al.'s paper): ``delta_i`` is
        ``v_i`` minus the mean of its polygon-edge neighbours. ``"cotangent"``: cotangent weights of the
        fan-triangulated mesh (``igl.cotmatrix``), normalised to sum to one per row; the
        ring is then the triangle neighbourhood.
    constraints : {"soft", "hard"}
        ``"soft"`` (default): the marker term ``weight * sum ||v'_j - u_j||^2`` of
        Sorkine et al.'s energy. ``"hard"``: the markers are fixed at their positions and
        only the other vertices are solved for.
    weight : float
        Weight of the soft marker term. The default 100 makes the soft mode practically
        hard (on the ICT face with 320 markers they land within 1e-4 of their
        displacement) while keeping Sorkine et al.'s least-squares form; 1 is the paper's
        unweighted energy. Ignored when ``constraints="hard"``.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.baselines import LaplacianDriver
    >>> model = load_face_model()
    >>> markers = np.arange(0, 11248, 200)
    >>> driver = LaplacianDriver(model.mesh(), markers)
    >>> np.allclose(driver.drive(model.neutral[markers]), model.neutral)
    True
    """

    name = "laplacian"
    min_markers = 3

    def __init__(self, mesh: Mesh, markers, *, faces=None, laplacian: str = "uniform", constraints: str = "soft",
                 weight: float = 100.0) -> None:
        super().__init__(mesh, markers, faces=faces)
        one_of(laplacian, LAPLACIAN_WEIGHTS, f"{self.name}: laplacian")
        one_of(constraints, LAPLACIAN_CONSTRAINTS, f"{self.name}: constraints")
        weight = positive_number(weight, f"{self.name}: weight")
        _require_connected_markers(self.mesh, self.markers, self.name)
        self.laplacian = laplacian
        self.constraints = constraints
        self.weight = weight

        residual = _similarity_invariant_residual(self.mesh, laplacian)
        normal = (residual.T @ residual).tocsr()
        n3 = 3 * self.n_vertices
        self._marker_dofs = (3 * self.markers[:, None] + np.arange(3)).ravel()
        if constraints == "soft":
            # the marker rows S (a selection, or surface-point weights), one copy per coordinate
            rows = constraint_matrix(self.surface_points if self.surface_points is not None else self.markers,
                                     self.mesh)[0]
            self._marker_rows_t = sp.kron(rows, sp.identity(3)).T.tocsr()  # (3N, 3m)
            system = normal + weight * (self._marker_rows_t @ self._marker_rows_t.T)
            self._free_dofs = np.arange(n3)
        else:
            free = np.ones(n3, dtype=bool)
            free[self._marker_dofs] = False
            self._free_dofs = np.flatnonzero(free)
            system = normal[self._free_dofs][:, self._free_dofs]
            self._coupling = normal[self._free_dofs][:, self._marker_dofs].tocsr()
        self._factor = Factor(system, singular_message=(
            f"{self.name}: the system is singular; the markers do not pin the mesh (too few, or all on one line)"))

    def _drive_frames(self, frames: np.ndarray) -> np.ndarray:
        n_frames = frames.shape[0]
        # marker displacements as (3m, F), dof order 3*vertex + coordinate
        disp = (frames - self.source_markers).reshape(n_frames, -1).T
        if self.constraints == "soft":
            solution = self._factor.solve(self.weight * (self._marker_rows_t @ disp))
        else:
            solution = np.zeros((3 * self.n_vertices, n_frames))
            solution[self._free_dofs] = self._factor.solve(-(self._coupling @ disp))
            solution[self._marker_dofs] = disp
        moved = solution.T.reshape(n_frames, self.n_vertices, 3)
        return self.mesh.vertices + moved


def _ring_laplacian(mesh: Mesh, laplacian: str) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """Row-normalised Laplacian (rows sum to 0, diagonal 1) and its ring pairs (i, j), self included."""
    n = mesh.n_vertices
    if laplacian == "uniform":
        e = edges(mesh.faces)
        adj = sp.coo_matrix((np.ones(2 * len(e)), (e.ravel(order="F"), e[:, ::-1].ravel(order="F"))),
                            shape=(n, n)).tocsr()
        offdiag = adj
    else:
        import igl

        tris = mesh.triangles()
        cot = igl.cotmatrix(mesh.vertices, tris).tocsr()
        e = edges(tris)
        # keep the whole triangle ring even where a cotangent weight happens to be zero
        pattern = sp.coo_matrix((np.ones(2 * len(e)), (e.ravel(order="F"), e[:, ::-1].ravel(order="F"))),
                                shape=(n, n)).tocsr()
        offdiag = cot.multiply(pattern).tocsr()
        adj = pattern
    row_sum = np.asarray(offdiag.sum(axis=1)).ravel()
    if np.any(np.abs(row_sum) < 1e-12 * max(np.abs(row_sum).max(), 1e-300)):
        bad = int(np.flatnonzero(np.abs(row_sum) < 1e-12 * max(np.abs(row_sum).max(), 1e-300))[0])
        raise FaceDriveError(
            f"laplacian: the {laplacian} weights of vertex {bad} sum to zero (degenerate triangles?); "
            "use laplacian='uniform'"
        )
    lap = (sp.identity(n, format="csr") - sp.diags(1.0 / row_sum) @ offdiag).tocsr()
    ring = (adj + sp.identity(n, format="csr")).tocoo()
    return lap, ring.row.astype(np.int64), ring.col.astype(np.int64)


def _skew(x: np.ndarray) -> np.ndarray:
    """[x]_x, the (..., 3, 3) matrices with [x]_x y = x cross y."""
    z = np.zeros(x.shape[:-1])
    return np.stack([
        np.stack([z, -x[..., 2], x[..., 1]], axis=-1),
        np.stack([x[..., 2], z, -x[..., 0]], axis=-1),
        np.stack([-x[..., 1], x[..., 0], z], axis=-1),
    ], axis=-2)


def _similarity_invariant_residual(mesh: Mesh, laplacian: str) -> sp.csr_matrix:
    """The (3N, 3N) matrix M with ``M vec(V') = L V' - T(V') delta`` (Sorkine et al. 2004, eq. 5)."""
    n = mesh.n_vertices
    v = mesh.vertices
    lap, rows, cols = _ring_laplacian(mesh, laplacian)
    ring_sum = sp.coo_matrix((np.ones(len(rows)), (rows, np.arange(len(rows)))), shape=(n, len(rows))).tocsr()
    ring_size = np.asarray(ring_sum.sum(axis=1)).ravel()
    centroid = (ring_sum @ v[cols]) / ring_size[:, None]
    p = v[cols] - centroid[rows]  # ring points about their centroid, one row per pair (i, j)
    spread = ring_sum @ np.einsum("pa,pa->p", p, p)
    outer = np.einsum("pa,pb->pab", p, p).reshape(len(p), 9)
    inertia = (spread[:, None, None] * np.eye(3)) - (ring_sum @ outer).reshape(n, 3, 3)
    if np.any(spread <= 0):
        raise FaceDriveError(f"laplacian: vertex {int(np.flatnonzero(spread <= 0)[0])} has a degenerate ring")
    # a collinear ring leaves the rotation about its line undetermined: pinv picks the smallest
    inertia_inv = np.linalg.pinv(inertia, rcond=1e-10, hermitian=True)
    delta = lap @ v
    d = delta[rows]
    blocks = (d[:, :, None] * p[:, None, :]) / spread[rows][:, None, None]
    blocks -= _skew(d) @ inertia_inv[rows] @ _skew(p)

    a, b = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    b_rows = (3 * rows[:, None, None] + a).ravel()
    b_cols = (3 * cols[:, None, None] + b).ravel()
    lap_coo = lap.tocoo()
    l_rows = (3 * lap_coo.row[:, None] + np.arange(3)).ravel()
    l_cols = (3 * lap_coo.col[:, None] + np.arange(3)).ravel()
    l_vals = np.repeat(lap_coo.data, 3)
    return sp.coo_matrix(
        (np.concatenate([l_vals, -blocks.ravel()]),
         (np.concatenate([l_rows, b_rows]), np.concatenate([l_cols, b_cols]))),
        shape=(3 * n, 3 * n),
    ).tocsr()
