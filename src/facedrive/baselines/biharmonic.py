"""Biharmonic deformation of the marker displacements (libigl's k-harmonic with k = 2).

The displacement field minimises the discrete bi-Laplacian energy ``d^T L M^-1 L d``
(cotangent Laplacian L and Voronoi mass matrix M of the fan-triangulated mesh) with the
marker displacements as hard boundary values (Jacobson, Tosun, Sorkine and Zorin,
"Mixed finite elements for variational surface modeling", SGP 2010; libigl's
``igl.harmonic(V, F, b, bc, k)``). It is linear in the boundary values, so the set-up calls
``igl.harmonic`` once with identity boundary data: that gives the (N, m) weight matrix W
(one factorisation, m right-hand sides), and a frame is one matrix product ``D = W (Y - S)``.
"""

from __future__ import annotations

import numpy as np

from ..errors import FaceDriveError, positive_int
from ..mesh import Mesh
from ._common import _MarkerDriver, _require_connected_markers

__all__ = ["BiharmonicDriver"]


class BiharmonicDriver(_MarkerDriver):
    """Drive a mesh by biharmonic interpolation of the marker displacements.

    Markers are hard constraints: they land exactly on their positions.

    Parameters
    ----------
    mesh : facedrive.Mesh or (N, 3) array
        The source mesh (polygons are fan-triangulated); every vertex on a polygon and
        every connected component holding a marker.
    markers : (m,) int array or SurfacePoints
        Vertex indices of the markers, at least 1. ``igl.harmonic`` takes vertex
        constraints only: a surface point constrains the corner of its polygon with the
        largest weight, which moves by the marker's displacement.
    faces : (F, K) int array, optional
        Polygons, when ``mesh`` is a vertex array.
    k : int
        Power of the Laplacian (default 2, biharmonic; 1 is harmonic, 3 triharmonic).

    Attributes
    ----------
    operator : (N, m) float64 array
        ``operator[n, j]``: displacement of vertex n per unit displacement of marker j
        (rows sum to one: a translation of all markers translates the mesh).

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.baselines import BiharmonicDriver
    >>> model = load_face_model()
    >>> markers = np.arange(0, 11248, 200)
    >>> driver = BiharmonicDriver(model.mesh(), markers)
    >>> np.allclose(driver.drive(model.neutral[markers] + 1.0), model.neutral + 1.0)
    True
    """

    name = "biharmonic"
    min_markers = 1

    def __init__(self, mesh: Mesh, markers, *, faces=None, k: int = 2) -> None:
        super().__init__(mesh, markers, faces=faces)
        k = positive_int(k, f"{self.name}: k")
        _require_connected_markers(self.mesh, self.markers, self.name)
        self.k = int(k)
        self.operator = _harmonic_weights(self.mesh, self.markers, self.k, self.name)

    def _drive_frames(self, frames: np.ndarray) -> np.ndarray:
        n_frames, m, _ = frames.shape
        disp = (frames - self.source_markers).transpose(1, 0, 2).reshape(m, n_frames * 3)
        moved = (self.operator @ disp).reshape(self.n_vertices, n_frames, 3).transpose(1, 0, 2)
        return self.mesh.vertices + moved


def _harmonic_weights(mesh: Mesh, markers: np.ndarray, k: int, name: str) -> np.ndarray:
    """(N, m) k-harmonic weights: ``igl.harmonic`` with identity boundary data.

    ``name`` is the driver that asks (messages name it). The weights of identity boundary
    data sum to one at every vertex (the constant function is k-harmonic); a solve that
    breaks this by more than rounding met a singular or near-singular system, which
    ``igl.harmonic`` does not report.
    """
    import igl

    try:
        weights = igl.harmonic(
            np.ascontiguousarray(mesh.vertices),
            np.ascontiguousarray(mesh.triangles()),
            np.ascontiguousarray(markers, dtype=np.int64),
            np.eye(len(markers)),
            k,
        )
    except RuntimeError:  # igl's "Failed to compute harmonic map": its factorisation failed
        weights = np.full((mesh.n_vertices, len(markers)), np.nan)
    if not np.all(np.isfinite(weights)) or np.abs(weights.sum(axis=1) - 1.0).max() > 1e-6:
        raise FaceDriveError(f"{name}: the {k}-harmonic system is singular (degenerate triangles?)")
    # the solver reproduces the boundary data up to rounding; make it exact
    weights[markers] = np.eye(len(markers))
    return weights
