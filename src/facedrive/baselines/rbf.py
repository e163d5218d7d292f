"""Radial-basis-function interpolation of the marker displacements (Pighin et al. 1998).

The displacement field is a sum of radial kernels centred on the source markers plus an
affine term,

    d(x) = sum_j c_j phi(||x - s_j||) + A x + t,
    with sum_j c_j = 0 and sum_j c_j s_j^T = 0,

fitted so that ``d(s_j)`` equals marker j's displacement. This is the interpolant of
Pighin, Hecker, Lischinski, Szeliski and Salesin, "Synthesizing realistic facial
expressions from photographs" (SIGGRAPH 1998, section 3.3, "model deformation"), the RBF
baseline the SSLPA paper compares with (its reference [10], fig. 20). Pighin et al. chose
``phi(r) = exp(-r / 64)``; that value comes from our reading of the paper (the search
tools at hand did not hold its text, so it is unconfirmed here) and is in the units of
their model. It is kept as the default ``length_scale`` and applied in the units of the
driven mesh: on the ICT-FaceKit face (cm, about 25 cm across) the kernel is then broad
and close to the polyharmonic ``-r``. ``kernel="thin_plate_spline"`` (``r^2 log r``)
gives the classical alternative.

The interpolant is linear in the data, so the set-up builds the (N, m) operator ``K``
once and a frame costs one matrix product ``D = K (Y - S)``; for the thin-plate spline
``K`` reproduces :class:`scipy.interpolate.RBFInterpolator` (tested).
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg
from scipy.spatial.distance import cdist

from ..errors import FaceDriveError, one_of, positive_number
from ..mesh import Mesh
from ._common import _MarkerDriver

__all__ = ["RBFDriver", "TPSDriver", "RBF_KERNELS"]

#: Kernel names accepted by :class:`RBFDriver`.
#: Largest gain accepted from marker motion to vertex motion (the operator's infinity norm):
#: an interpolant of well-placed markers moves a vertex at most a few times the markers' motion.
MAX_GAIN = 1e4

RBF_KERNELS = ("exponential", "thin_plate_spline")


class RBFDriver(_MarkerDriver):
    """Drive a mesh by RBF interpolation of the marker displacements.

    Every vertex moves by the value at its source position of the interpolant
    ``d(x) = sum_j c_j phi(||x - s_j||) + A x + t`` through the marker displacements
    (Pighin et al. 1998, section 3.3). The mesh connectivity is not used: distances are
    Euclidean, which is this baseline's known weakness across the lips.

    Parameters
    ----------
    mesh : facedrive.Mesh or (N, 3) array
        The source (neutral) mesh, N vertices.
    markers : (m,) int array or SurfacePoints
        Vertex indices of the markers, or points on the surface (the kernels are centred
        on the points themselves, so surface points are used exactly); unique, at least 4
        and not all on one plane (the affine term needs them).
    faces : (F, K) int array, optional
        Polygons, when ``mesh`` is a vertex array.
    kernel : {"exponential", "thin_plate_spline"}
        ``"exponential"`` (default): ``phi(r) = exp(-r / length_scale)``, Pighin et al.'s
        kernel. ``"thin_plate_spline"``: ``phi(r) = r^2 log r``.
    length_scale : float
        Length of the exponential kernel in mesh units (default 64, Pighin et al.'s value);
        ignored by the thin-plate spline.

    Attributes
    ----------
    operator : (N, m) float64 array
        ``operator[n, j]``: displacement of vertex n per unit displacement of marker j.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.baselines import RBFDriver
    >>> model = load_face_model()
    >>> markers = np.arange(0, 11248, 200)
    >>> driver = RBFDriver(model.mesh(), markers)
    >>> driver.drive(model.neutral[markers]).shape
    (11248, 3)
    """

    name = "rbf"
    min_markers = 4

    def __init__(self, mesh: Mesh, markers, *, faces=None, kernel: str = "exponential",
                 length_scale: float = 64.0) -> None:
        super().__init__(mesh, markers, faces=faces)
        one_of(kernel, RBF_KERNELS, f"{self.name}: kernel")
        length_scale = positive_number(length_scale, f"{self.name}: length_scale")
        self.kernel = kernel
        self.length_scale = length_scale
        self.operator = self._build_operator()

    def _phi(self, r: np.ndarray) -> np.ndarray:
        if self.kernel == "exponential":
            return np.exp(-r / self.length_scale)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(r > 0, r * r * np.log(np.where(r > 0, r, 1.0)), 0.0)

    def _affine_basis(self, x: np.ndarray) -> np.ndarray:
        # centred and scaled coordinates: the same affine space, a better-conditioned system
        return np.hstack([np.ones((len(x), 1)), (x - self._centre) / self._scale])

    def _build_operator(self) -> np.ndarray:
        src = self.source_markers
        m = len(src)
        self._centre = src.mean(axis=0)
        self._scale = float(np.abs(src - self._centre).max()) or 1.0
        p = self._affine_basis(src)
        if np.linalg.matrix_rank(p) < 4:
            raise FaceDriveError(
                f"{self.name}: the markers lie on one plane (or line); the affine term needs "
                "at least 4 markers not all coplanar"
            )
        system = np.zeros((m + 4, m + 4))
        system[:m, :m] = self._phi(cdist(src, src))
        system[:m, m:] = p
        system[m:, :m] = p.T
        rhs = np.zeros((m + 4, m))
        rhs[:m] = np.eye(m)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)  # judged by the gain below
                coefficients = scipy.linalg.solve(system, rhs, assume_a="sym")
        except (np.linalg.LinAlgError, scipy.linalg.LinAlgError) as exc:
            raise FaceDriveError(f"{self.name}: the interpolation system is singular ({exc})") from None
        vertices = self.mesh.vertices
        operator = self._phi(cdist(vertices, src)) @ coefficients[:m] + self._affine_basis(vertices) @ coefficients[m:]
        # nearly coplanar or nearly coincident markers pass the rank test, yet the solve of
        # their ill-conditioned system moves vertices 1e15 times the markers' motion
        gain = float(np.abs(operator).sum(axis=1).max()) if operator.size else 0.0
        if not gain < MAX_GAIN:
            raise FaceDriveError(
                f"{self.name}: the interpolation system is ill-conditioned (a vertex would move {gain:.1e} times "
                f"the markers' motion, limit {MAX_GAIN:.0e}): markers nearly coincident or nearly on one plane"
            )
        return operator

    def _drive_frames(self, frames: np.ndarray) -> np.ndarray:
        n_frames, m, _ = frames.shape
        disp = (frames - self.source_markers).transpose(1, 0, 2).reshape(m, n_frames * 3)
        moved = (self.operator @ disp).reshape(self.n_vertices, n_frames, 3).transpose(1, 0, 2)
        return self.mesh.vertices + moved


class TPSDriver(RBFDriver):
    """:class:`RBFDriver` with the thin-plate spline ``r^2 log r`` plus affine term.

    Parameters
    ----------
    mesh : facedrive.Mesh or (N, 3) array
    markers : (m,) int array
        At least 4, not all coplanar.
    faces : (F, K) int array, optional
        Polygons, when ``mesh`` is a vertex array.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.baselines import TPSDriver
    >>> model = load_face_model()
    >>> markers = np.arange(0, 11248, 200)
    >>> TPSDriver(model.mesh(), markers).drive(model.neutral[markers]).shape
    (11248, 3)
    """

    name = "rbf-tps"

    def __init__(self, mesh: Mesh, markers, *, faces=None) -> None:
        super().__init__(mesh, markers, faces=faces, kernel="thin_plate_spline")
