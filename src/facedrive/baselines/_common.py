"""What every comparison baseline shares: input checks and the single-frame/batch plumbing.

Each baseline follows :class:`facedrive.FaceDriver`'s contract: the expensive set-up (a
factorisation or a dense linear operator) happens once in ``__init__(mesh, markers,
**params)``, and ``drive`` maps the markers' new positions, (m, 3) for one frame or
(F, m, 3) for a batch, to the whole mesh, (N, 3) or (F, N, 3).
"""

from __future__ import annotations

import numpy as np

from ..errors import FaceDriveError, real_array
from ..mesh import Mesh, as_mesh, check_drivable_scale, connected_components
from ..solve import validate_markers
from ..surface_points import SurfacePoints


class _MarkerDriver:
    """Base class: validates the mesh, the marker indices and every ``drive`` input.

    Subclasses set ``name`` and ``min_markers`` and implement ``_drive_frames``, which
    receives validated (F, m, 3) float64 positions with F >= 1 and returns (F, N, 3).

    Markers may be vertex indices or :class:`facedrive.SurfacePoints`. For surface points,
    ``source_markers`` holds the points' source positions and ``markers`` the corner of each
    point with the largest weight, which methods that take vertex constraints only move by
    the marker's displacement (see :meth:`_vertex_targets`).
    """

    name: str = ""
    #: The fewest markers the method can work with.
    min_markers: int = 1

    def __init__(self, mesh: Mesh, markers, *, faces=None) -> None:
        self.mesh = as_mesh(mesh, faces, name=f"{self.name}: mesh")
        check_drivable_scale(self.mesh, self.name)
        #: The surface points the markers are bound to, or None for vertex markers.
        self.surface_points = markers if isinstance(markers, SurfacePoints) else None
        if self.surface_points is not None:
            nearest = markers.nearest_vertices(self.mesh)
            self.markers = _validated_markers(nearest, self.mesh.n_vertices, self.min_markers,
                                              f"{self.name}: surface points' largest-weight corners")
            #: Source (rest) positions of the markers, (m, 3).
            self.source_markers = markers.positions(self.mesh)
        else:
            self.markers = _validated_markers(markers, self.mesh.n_vertices, self.min_markers, self.name)
            self.source_markers = self.mesh.vertices[self.markers]

    def _vertex_targets(self, frames: np.ndarray) -> np.ndarray:
        """Positions for the vertex ``markers``: each moves by its marker's displacement, (F, m, 3)."""
        if self.surface_points is None:
            return frames
        return frames + (self.mesh.vertices[self.markers] - self.source_markers)

    @property
    def n_vertices(self) -> int:
        return self.mesh.n_vertices

    @property
    def n_markers(self) -> int:
        return int(self.markers.shape[0])

    def drive(self, positions) -> np.ndarray:
        """Deform the source mesh so that the markers move to ``positions``.

        Parameters
        ----------
        positions : (m, 3) or (F, m, 3) array
            New positions of the markers, in the order of ``markers``; a batch of F frames
            is solved without re-factorising anything.

        Returns
        -------
        (N, 3) or (F, N, 3) float64 array
            The driven mesh vertices, in the mesh's own vertex order.

        Raises
        ------
        FaceDriveError
            If ``positions`` is not finite or not shaped (m, 3) / (F, m, 3).
        """
        frames, single = _validated_positions(positions, self.n_markers, self.name)
        if frames.shape[0] == 0:
            return np.empty((0, self.n_vertices, 3))
        out = self._drive_frames(frames)
        return out[0] if single else out

    def _drive_frames(self, frames: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_vertices={self.n_vertices}, n_markers={self.n_markers})"


def _validated_markers(markers, n_vertices: int, minimum: int, method: str) -> np.ndarray:
    idx = validate_markers(markers, n_vertices, name=f"{method}: markers")
    if idx.size < minimum:
        raise FaceDriveError(f"{method}: needs at least {minimum} markers, got {idx.size}")
    return idx


def _validated_positions(positions, n_markers: int, method: str) -> tuple[np.ndarray, bool]:
    y = real_array(positions, f"{method}: positions")
    if y.ndim == 2 and y.shape == (n_markers, 3):
        single = True
        y = y[None]
    elif y.ndim == 3 and y.shape[1:] == (n_markers, 3):
        single = False
    else:
        raise FaceDriveError(
            f"{method}: positions must have shape ({n_markers}, 3) or (F, {n_markers}, 3), got {y.shape}"
        )
    if not np.all(np.isfinite(y)):
        raise FaceDriveError(f"{method}: positions contain NaN or infinite values")
    return y, single


def _require_connected_markers(mesh: Mesh, markers: np.ndarray, method: str) -> None:
    """Mesh-based methods need every vertex on a polygon and a marker on every component.

    Otherwise their systems are singular: a component without a marker floats freely.
    """
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[mesh.faces[mesh.faces >= 0]] = True
    if not used.all():
        first = int(np.flatnonzero(~used)[0])
        raise FaceDriveError(
            f"{method}: {int((~used).sum())} vertices belong to no polygon (first: vertex {first}); "
            "remove unreferenced vertices first"
        )
    n_comp, labels = connected_components(mesh.n_vertices, mesh.faces)
    covered = np.zeros(n_comp, dtype=bool)
    covered[labels[markers]] = True
    if not covered.all():
        missing = np.flatnonzero(~covered)
        raise FaceDriveError(
            f"{method}: {missing.size} of {n_comp} connected components hold no marker "
            f"(e.g. the one with vertex {int(np.flatnonzero(labels == missing[0])[0])}); "
            "every component needs at least one"
        )
