"""As-rigid-as-possible deformation with the markers as handles (libigl's ARAP).

Sorkine and Alexa, "As-rigid-as-possible surface modeling" (SGP 2007): the deformed
positions minimise ``sum_i sum_{j in ring(i)} w_ij || (v'_i - v'_j) - R_i (v_i - v_j) ||^2``
over positions and per-vertex rotations R_i, alternating a local step (one 3 x 3 SVD per
vertex) and a global step (one sparse solve). libigl's ``arap_precomputation`` factors the
global step once for the mesh and the handle set (spokes-and-rims energy, cotangent
weights, on the fan-triangulated mesh); ``arap_solve`` runs ``max_iter`` local/global
iterations with the handles fixed exactly.

ARAP is nonlinear: every frame needs its own iterations, so ``drive`` on a batch loops over
the frames (the factorisation is still shared). Each frame starts from the same initial
guess, by default the biharmonic deformation of the marker displacements, so a frame's
result does not depend on the other frames of the batch.

libigl fits the rotations with a single-precision 3 x 3 SVD, so even labels equal to the
source come back only to about 1e-5 of the mesh's size (1e-4 cm on the ICT face).
"""

from __future__ import annotations

import numpy as np

from ..errors import FaceDriveError, one_of, positive_int
from ..mesh import Mesh
from ._common import _MarkerDriver, _require_connected_markers
from .biharmonic import _harmonic_weights

__all__ = ["ARAPDriver", "ARAP_INITIAL_GUESSES"]

#: Initial guesses accepted by :class:`ARAPDriver`.
ARAP_INITIAL_GUESSES = ("biharmonic", "source")


class ARAPDriver(_MarkerDriver):
    """Drive a mesh by as-rigid-as-possible deformation with the markers as handles.

    Markers are hard constraints: they land exactly on their positions.

    Parameters
    ----------
    mesh : facedrive.Mesh or (N, 3) array
        The source mesh (polygons are fan-triangulated); every vertex on a polygon and
        every connected component holding a marker.
    markers : (m,) int array or SurfacePoints
        Vertex indices of the handles, at least 1. libigl's ARAP takes vertex handles
        only: a surface point constrains the corner of its polygon with the largest
        weight, which moves by the marker's displacement (the point itself then misses
        its marker by up to the distance from the point to that corner).
    faces : (F, K) int array, optional
        Polygons, when ``mesh`` is a vertex array.
    max_iter : int
        Local/global iterations per frame (default 10, libigl's default).
    initial : {"biharmonic", "source"}
        Initial guess of every frame: the biharmonic deformation of the marker
        displacements (default; one extra (N, m) operator built at set-up, see
        :class:`~facedrive.baselines.BiharmonicDriver`) or the undeformed source.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.baselines import ARAPDriver
    >>> model = load_face_model()
    >>> markers = np.arange(0, 11248, 200)
    >>> driver = ARAPDriver(model.mesh(), markers, max_iter=2)
    >>> driver.drive(model.neutral[markers]).shape
    (11248, 3)
    """

    name = "arap"
    min_markers = 1

    def __init__(self, mesh: Mesh, markers, *, faces=None, max_iter: int = 10, initial: str = "biharmonic") -> None:
        super().__init__(mesh, markers, faces=faces)
        max_iter = positive_int(max_iter, f"{self.name}: max_iter")
        one_of(initial, ARAP_INITIAL_GUESSES, f"{self.name}: initial")
        _require_connected_markers(self.mesh, self.markers, self.name)
        import igl

        self.max_iter = int(max_iter)
        self.initial = initial
        self._triangles = np.ascontiguousarray(self.mesh.triangles())
        self._data = igl.ARAPData()
        self._data.max_iter = self.max_iter
        # the first guess first: it names a singular system; igl's own failure is a bare RuntimeError
        self._initial_operator = (
            _harmonic_weights(self.mesh, self.markers, 2, self.name) if initial == "biharmonic" else None
        )
        try:
            igl.arap_precomputation(
                np.ascontiguousarray(self.mesh.vertices), self._triangles, 3,
                np.ascontiguousarray(self.markers, dtype=np.int32), self._data,
            )
        except RuntimeError:
            raise FaceDriveError(f"{self.name}: the ARAP system cannot be factored (degenerate triangles?)") from None

    def _drive_frames(self, frames: np.ndarray) -> np.ndarray:
        import igl

        source = self.mesh.vertices
        if self._initial_operator is None:
            guesses = np.broadcast_to(source, (len(frames),) + source.shape)
        else:
            disp = frames - self.source_markers
            guesses = source + np.einsum("nm,fmc->fnc", self._initial_operator, disp)
        handles = self._vertex_targets(frames)
        out = np.empty((len(frames),) + source.shape)
        # nonlinear: every frame runs its own local/global iterations (shared factorisation)
        for f in range(len(frames)):
            out[f] = igl.arap_solve(np.ascontiguousarray(handles[f]), self._data, np.ascontiguousarray(guesses[f]))
        if not np.all(np.isfinite(out)):
            raise FaceDriveError(f"{self.name}: the ARAP solve diverged (non-finite positions)")
        return out
