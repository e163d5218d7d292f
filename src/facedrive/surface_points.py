"""Markers bound to points on the surface: a polygon and weights over its corners.

A marker on a real face rarely sits exactly on a vertex. :class:`SurfacePoints` binds each
marker to a polygon of the mesh and weights over that polygon's corners (barycentric for a
triangle, bilinear or mean-value for a quad, summing to 1), so the constraint of the
semi-supervised solve becomes a row of weights: ``S`` in method.md eq. 16-20 is then the
sparse (m, N) matrix :func:`constraint_matrix` builds, with 3-4 entries a row, instead of a
selection of vertices. Vertex markers are the special case of one-hot weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import FaceDriveError, vertex_indices

__all__ = ["SurfacePoints", "constraint_matrix", "polygon_of_triangle", "WEIGHT_TOLERANCE"]

#: How far a weight may fall below 0, and a row's sum stray from 1.
WEIGHT_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class SurfacePoints:
    """Points on a mesh's surface, each a polygon and weights over its corners.

    Parameters
    ----------
    faces : (m,) int array
        Polygon of each point: a row index into ``mesh.faces``.
    weights : (m, K) float array
        Weight of each of the polygon's corners, in the polygon's corner order; finite,
        >= -1e-6, each row summing to 1 within 1e-6. ``K`` may be smaller than the mesh's
        polygon width (missing corners weigh 0); a padding corner (-1) must weigh 0.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.surface_points import SurfacePoints
    >>> quad = fd.Mesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.]]), np.array([[0, 1, 2, 3]]))
    >>> centre = SurfacePoints([0], [[0.25, 0.25, 0.25, 0.25]])
    >>> centre.positions(quad)
    array([[0.5, 0.5, 0. ]])
    >>> centre.nearest_vertices(quad)
    array([0])
    """

    faces: np.ndarray
    weights: np.ndarray

    def __post_init__(self):
        try:
            faces = np.asarray(self.faces)
            weights = np.asarray(self.weights)
        except (TypeError, ValueError):
            raise FaceDriveError("markers: surface-point faces and weights must be arrays") from None
        if faces.ndim != 1 or faces.size == 0:
            raise FaceDriveError(f"markers: surface-point faces must be a non-empty 1-D array, got shape {faces.shape}")
        if faces.dtype == bool or not np.issubdtype(faces.dtype, np.integer):
            raise FaceDriveError("markers: surface-point faces must be integer polygon indices")
        if weights.ndim != 2 or weights.shape[0] != faces.shape[0] or weights.shape[1] == 0:
            raise FaceDriveError(
                f"markers: surface-point weights must have shape ({faces.shape[0]}, K), got {weights.shape}"
            )
        if not (np.issubdtype(weights.dtype, np.floating) or np.issubdtype(weights.dtype, np.integer)) \
                or weights.dtype == bool:
            raise FaceDriveError(f"markers: surface-point weights must be real numbers, got dtype {weights.dtype}")
        weights = weights.astype(np.float64)
        if not np.isfinite(weights).all():
            raise FaceDriveError(f"markers: point {int(np.flatnonzero(~np.isfinite(weights).all(1))[0])} has a "
                                 "non-finite weight")
        negative = (weights < -WEIGHT_TOLERANCE).any(axis=1)
        if negative.any():
            raise FaceDriveError(f"markers: point {int(np.flatnonzero(negative)[0])} has a negative weight")
        off = np.abs(weights.sum(axis=1) - 1.0) > WEIGHT_TOLERANCE
        if off.any():
            p = int(np.flatnonzero(off)[0])
            raise FaceDriveError(f"markers: the weights of point {p} sum to {weights[p].sum():.9g}, not 1")
        object.__setattr__(self, "faces", faces.astype(np.int64))
        object.__setattr__(self, "weights", weights)

    def __len__(self) -> int:
        return int(self.faces.shape[0])

    @classmethod
    def from_vertices(cls, vertices, mesh) -> SurfacePoints:
        """One-hot surface points at the given vertices (each on the first polygon that uses it).

        Parameters
        ----------
        vertices : (m,) int array
        mesh : Mesh

        Returns
        -------
        SurfacePoints
        """
        idx = vertex_indices(vertices, mesh.n_vertices, "markers")
        faces = mesh.faces
        flat = faces.ravel()
        used, first = np.unique(flat, return_index=True)  # row-major: the first polygon using a vertex
        hits = np.full(mesh.n_vertices, -1, dtype=np.int64)
        hits[used[used >= 0]] = first[used >= 0] // faces.shape[1]
        if (hits[idx] < 0).any():
            v = int(idx[hits[idx] < 0][0])
            raise FaceDriveError(f"markers: vertex {v} belongs to no polygon")
        weights = (faces[hits[idx]] == idx[:, None]).astype(np.float64)
        return cls(hits[idx], weights)

    @classmethod
    def on_triangles(cls, mesh, triangles, weights) -> SurfacePoints:
        """Points given on the fan triangles of ``mesh.triangles()``, written on their polygons.

        Parameters
        ----------
        mesh : Mesh
        triangles : (m,) int array
            Rows of ``mesh.triangles()`` (the fan triangulation of the polygons).
        weights : (m, 3) float array
            Barycentric weights on each triangle's corners, summing to 1.

        Returns
        -------
        SurfacePoints
            On each triangle's polygon, the weights at the polygon's corners (0 on the
            corners the triangle lacks).

        Examples
        --------
        >>> import numpy as np, facedrive as fd
        >>> from facedrive.surface_points import SurfacePoints
        >>> quad = fd.Mesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.]]), np.array([[0, 1, 2, 3]]))
        >>> points = SurfacePoints.on_triangles(quad, [1], [[0.5, 0.0, 0.5]])  # triangle 0-2-3
        >>> points.weights.tolist(), points.positions(quad).tolist()
        ([[0.5, 0.0, 0.0, 0.5]], [[0.0, 0.5, 0.0]])
        """
        faces = mesh.faces
        k = faces.shape[1]
        polygon, slot = polygon_of_triangle(faces)
        triangles = np.asarray(triangles, dtype=np.int64)
        weights = np.asarray(weights, dtype=np.float64)
        if triangles.ndim != 1 or weights.shape != (len(triangles), 3):
            raise FaceDriveError(f"markers: expected (m,) triangles and (m, 3) weights, got {triangles.shape} and "
                                 f"{weights.shape}")
        if ((triangles < 0) | (triangles >= len(polygon))).any():
            raise FaceDriveError(f"markers: triangle index outside the mesh's 0..{len(polygon) - 1}")
        full = np.zeros((len(triangles), k))
        rows = np.repeat(np.arange(len(triangles)), 3)
        np.add.at(full, (rows, slot[triangles].ravel()), weights.ravel())
        return cls(polygon[triangles], full)

    def corners(self, mesh) -> np.ndarray:
        """The vertex of each weight, (m, K) int64 with -1 for padding; checks the points against ``mesh``.

        Raises
        ------
        FaceDriveError
            If a face index is outside the mesh, a point has more weights than its polygon
            has corners, or a padding corner carries weight.
        """
        n_faces, width = mesh.faces.shape
        bad = (self.faces < 0) | (self.faces >= n_faces)
        if bad.any():
            raise FaceDriveError(f"markers: point {int(np.flatnonzero(bad)[0])} names face {int(self.faces[bad][0])}, "
                                 f"outside the mesh's 0..{n_faces - 1}")
        k = self.weights.shape[1]
        if k > width:
            heavy = (np.abs(self.weights[:, width:]) > WEIGHT_TOLERANCE).any(axis=1)
            if heavy.any():
                raise FaceDriveError(f"markers: point {int(np.flatnonzero(heavy)[0])} has {k} weights but the mesh's "
                                     f"polygons have at most {width} corners")
            k = width
        corners = mesh.faces[self.faces, :k]
        padded = (corners < 0) & (np.abs(self.weights[:, :k]) > WEIGHT_TOLERANCE)
        if padded.any():
            p = int(np.flatnonzero(padded.any(axis=1))[0])
            raise FaceDriveError(f"markers: point {p} puts weight on a corner that face {int(self.faces[p])} lacks")
        return corners

    def matrix(self, mesh) -> sp.csr_matrix:
        """The (m, N) constraint matrix ``S``: row i holds point i's weights at its corners.

        Returns
        -------
        (m, N) scipy.sparse.csr_matrix
            Rows sum to 1 (eq. 16-20's ``S``, a selection for vertex markers).
        """
        corners = self.corners(mesh)
        k = corners.shape[1]
        w = self.weights[:, :k]
        keep = (corners >= 0) & (w != 0)
        rows = np.broadcast_to(np.arange(len(self))[:, None], corners.shape)[keep]
        return sp.csr_matrix((w[keep], (rows, corners[keep])), shape=(len(self), mesh.n_vertices))

    def nearest_vertices(self, mesh) -> np.ndarray:
        """The corner with the largest weight of each point, (m,) int64 vertex indices."""
        corners = self.corners(mesh)
        w = np.where(corners >= 0, self.weights[:, : corners.shape[1]], -np.inf)
        return corners[np.arange(len(self)), np.argmax(w, axis=1)]

    def positions(self, mesh, vertices=None) -> np.ndarray:
        """The points' positions on ``mesh``, or on deformed ``vertices`` of it.

        Parameters
        ----------
        mesh : Mesh
        vertices : (N, 3) or (F, N, 3) array, optional
            Deformed positions of the mesh's vertices (default: ``mesh.vertices``).

        Returns
        -------
        (m, 3) or (F, m, 3) float64
        """
        S = self.matrix(mesh)
        v = mesh.vertices if vertices is None else np.asarray(vertices, dtype=np.float64)
        if v.ndim == 3:
            f, n, _ = v.shape
            return np.asarray(S @ v.transpose(1, 0, 2).reshape(n, 3 * f)).reshape(len(self), f, 3).transpose(1, 0, 2)
        return np.asarray(S @ v)


def polygon_of_triangle(faces) -> tuple[np.ndarray, np.ndarray]:
    """For each fan triangle of ``triangulate(faces)``: its polygon and its corners' positions in it.

    Parameters
    ----------
    faces : (P, K) int array
        Polygons, -1 padded.

    Returns
    -------
    polygon : (T,) int64
    slot : (T, 3) int64
        The polygon corner of each triangle corner.

    Examples
    --------
    >>> import numpy as np
    >>> polygon, slot = polygon_of_triangle(np.array([[0, 1, 2, 3]]))
    >>> polygon.tolist(), slot.tolist()
    ([0, 0], [[0, 1, 2], [0, 2, 3]])
    """
    faces = np.asarray(faces)
    k = faces.shape[1]
    polygon = np.repeat(np.arange(len(faces)), k - 2)
    slot = np.stack([np.zeros((len(faces), k - 2), np.int64),
                     np.tile(np.arange(1, k - 1), (len(faces), 1)),
                     np.tile(np.arange(2, k), (len(faces), 1))], axis=2).reshape(-1, 3)
    real = (faces[polygon[:, None], slot] >= 0).all(axis=1)  # same filter as triangulate
    return polygon[real], slot[real]


def constraint_matrix(markers, mesh, *, name: str = "markers") -> tuple[sp.csr_matrix, np.ndarray | None]:
    """The (m, N) constraint matrix ``S`` of vertex-index or surface-point markers.

    Parameters
    ----------
    markers : (m,) int array or SurfacePoints
    mesh : Mesh
    name : str
        What to call the markers in messages.

    Returns
    -------
    S : (m, N) scipy.sparse.csr_matrix
        A selection for vertex markers, weight rows for surface points.
    vertices : (m,) int64 array or None
        The vertex indices when the markers are vertices, else None.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.surface_points import constraint_matrix
    >>> tri = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> constraint_matrix([2, 0], tri)[0].toarray()
    array([[0., 0., 1.],
           [1., 0., 0.]])
    """
    n = mesh.n_vertices
    if isinstance(markers, SurfacePoints):
        return markers.matrix(mesh), None
    idx = vertex_indices(markers, n, name)
    return sp.csr_matrix((np.ones(len(idx)), (np.arange(len(idx)), idx)), shape=(len(idx), n)), idx
