"""The one registry of face drivers: SSLPA and the baselines it is compared with.

Every driver here has a name, a one-line help, the parameters a command line may set (each
with its default, choices and help, declared once in :data:`SSLPA_PARAMETERS`) and a
builder. Every command (``drive``, ``animate``, ``batch``, ``evaluate``, ``plan-markers``)
builds its ``--method`` option from this table, and :data:`DEFAULT_DRIVER` is the one
default of the library and of every command.

``make_driver(name, mesh, markers, anchors=..., **params)`` returns an object that follows
one protocol, whatever the method::

    driver.drive(positions, *, missing="error", out=None)   # (m, 3) -> (N, 3), (F, m, 3) -> (F, N, 3)
    driver.solves_missing                                     # whether missing="solve" is possible
    driver.mesh, driver.n_markers

SSLPA (:class:`facedrive.FaceDriver`) holds anchors as labels and solves missing markers per
frame; a baseline knows neither, so :class:`AnchoredBaseline` gives it anchors as extra
markers held at their rest positions and refuses missing markers with a clear message. No
caller needs to know which kind of driver it holds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import FaceDriveError, one_of
from .mesh import Mesh, as_mesh
from .solve import (DIMS, FORMULATIONS, METHODS, PATCH_KINDS, SOLVERS, UNLABELLED, FaceDriver, Formulation, PatchModel,
                    SolveOptions)

__all__ = ["make_driver", "driver_names", "canonical_driver_name", "driver_spec", "DriverSpec", "Parameter",
           "DEFAULT_DRIVER", "SSLPA_PARAMETERS", "AnchoredBaseline"]

#: The driver of every command and of the library when none is named: SSLPA with LTSA patches
#: (0.065 cm against 0.197 cm for LLE on the bundled take, no flipped triangles on the real jaw
#: take where LLE flips 189; docs/method-choices.md).
DEFAULT_DRIVER = "sslpa-ltsa"


@dataclass(frozen=True)
class Parameter:
    """One driver parameter: its keyword, default, allowed values and help, declared once.

    Attributes
    ----------
    name : str
        The keyword of :func:`make_driver` (``--name`` with dashes on the command line).
    default : object
        The library's default; the command line's default is the same object.
    help : str
        What it does (the command line's help, without the default).
    choices : tuple, optional
        The allowed values, when there is a list.
    type : callable
        Converts a command-line string (``int``, ``float``, ``str``).
    flag : str, optional
        Exposed on the command line as this on/off flag instead (the flag sets ``flag_value``).
    flag_value : object
        The value the flag sets.
    """

    name: str
    default: object
    help: str
    choices: tuple | None = None
    type: object = str
    flag: str | None = None
    flag_value: object = None

    @property
    def option(self) -> str:
        """The command-line spelling."""
        return self.flag or "--" + self.name.replace("_", "-")


#: The SSLPA parameters a command line may set; the defaults are FaceDriver's own (its
#: PatchModel, Formulation and SolveOptions), chosen from benchmarks/bench_core.py across the
#: ICT pairs (docs/method-choices.md).
SSLPA_PARAMETERS = (
    Parameter("dim", PatchModel.dim, "LTSA intrinsic dimension", choices=DIMS, type=int),
    Parameter("beta", Formulation.beta, "weight of the motion data, 'inf' pins the markers", type=float),
    Parameter("patches", PatchModel.patches, "patch neighbourhood from the mesh connectivity", choices=PATCH_KINDS),
    Parameter("k", PatchModel.k, "ring radius for --patches k-ring", type=int),
    Parameter("formulation", Formulation.unknowns, "solve for X - X_s or for X (eq. 16 exactly)",
              choices=FORMULATIONS),
    Parameter("solver", SolveOptions.solver, "sparse Cholesky backend (auto: the fastest installed)", choices=SOLVERS),
    Parameter("unlabelled", Formulation.unlabelled, "leave connected components without any marker unchanged "
              "instead of refusing", choices=UNLABELLED, flag="--keep-unlabelled", flag_value="keep"),
)


@dataclass(frozen=True)
class DriverSpec:
    """One entry of the registry.

    Attributes
    ----------
    name : str
    help : str
    builder : callable
        ``builder(mesh, markers, anchors=..., **params)`` -> a driver of the one protocol.
    parameters : tuple of Parameter
        What a command line may set for this driver.
    solves_missing : bool
        Whether it solves frames with missing markers.
    take_defaults : dict
        Keywords a whole take's driver is built with unless given (SSLPA: a float32 operator,
        half the memory and time, errors about 1e-7 of the face's size).
    """

    name: str
    help: str
    builder: object
    parameters: tuple = ()
    solves_missing: bool = False
    take_defaults: dict = field(default_factory=dict)

    def build(self, mesh: Mesh, markers, *, anchors=None, **params):
        """The driver for ``mesh`` and ``markers`` (see :func:`make_driver`)."""
        return self.builder(mesh, markers, anchors=anchors, **params)


def _sslpa(method: str):
    def build(mesh, markers, *, anchors=None, **params):  # anchors are SSLPA labels
        return FaceDriver(mesh, markers, method=method, anchors=anchors if anchors is not None and len(anchors) else None,
                          **params)

    return build


def _baseline(cls):
    def build(mesh, markers, *, anchors=None, **params):  # anchors become markers held at rest
        return AnchoredBaseline(cls, mesh, markers, anchors=anchors, **params)

    return build


def _registry() -> dict[str, DriverSpec]:
    from .baselines import BASELINES

    reg = {f"sslpa-{m}": DriverSpec(f"sslpa-{m}", f"SSLPA with {m.upper()} patches", _sslpa(m), SSLPA_PARAMETERS,
                                    True, {"dtype": "float32"})
           for m in METHODS}
    for name, cls in BASELINES.items():
        reg[name] = DriverSpec(name, (cls.__doc__ or name).strip().splitlines()[0].rstrip("."), _baseline(cls))
    return reg


def driver_names() -> list[str]:
    """Names accepted by :func:`make_driver`, the default first.

    Examples
    --------
    >>> driver_names()[0]
    'sslpa-ltsa'
    """
    names = list(_registry())
    names.remove(DEFAULT_DRIVER)
    return [DEFAULT_DRIVER, *names]


def canonical_driver_name(name) -> str:
    """A registry name; the bare patch models (``"ltsa"``, ``"lle"``) mean their SSLPA driver.

    Examples
    --------
    >>> canonical_driver_name("lle"), canonical_driver_name("rbf")
    ('sslpa-lle', 'rbf')
    """
    return f"sslpa-{name}" if name in METHODS else name


def driver_spec(name: str, *, what: str = "method") -> DriverSpec:
    """The registry entry of ``name`` (bare ``ltsa`` / ``lle`` accepted), or a FaceDriveError naming ``what``.

    Examples
    --------
    >>> driver_spec("ltsa").name
    'sslpa-ltsa'
    """
    reg = _registry()
    return reg[one_of(canonical_driver_name(name), driver_names(), what)]


def make_driver(method: str, mesh, markers, *, anchors=None, **params):
    """Build a face driver by name; every driver follows the same ``drive`` protocol.

    Parameters
    ----------
    method : str
        ``"sslpa-ltsa"`` (:data:`DEFAULT_DRIVER`), ``"sslpa-lle"``, or a baseline: see
        :func:`driver_names`. ``"ltsa"`` and ``"lle"`` mean the SSLPA ones.
    mesh : Mesh or (V, F) tuple
        The neutral source face: a Mesh, or a pair of vertex (N, 3) and face (F, K) arrays.
    markers : (m,) int array or SurfacePoints
        Feature vertex indices, or points on the surface (every driver takes them; see each
        baseline for how it uses them).
    anchors : (a,) int array, optional
        Vertices held at rest: SSLPA labels, a baseline's extra markers at their rest positions.
    **params
        Passed to the driver's constructor (for SSLPA: dim, beta, patches, formulation, ...).

    Returns
    -------
    driver with ``.drive(positions, *, missing="error", out=None)``

    Examples
    --------
    >>> import facedrive as fd
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> drv = fd.make_driver("sslpa-ltsa", model.mesh(), model.landmarks)
    >>> drv.drive(model.neutral[model.landmarks]).shape
    (11248, 3)
    """
    spec = driver_spec(method)
    if isinstance(mesh, tuple):
        if len(mesh) != 2:
            raise FaceDriveError(f"mesh: a tuple mesh must be (vertices, faces), got {len(mesh)} items")
        mesh = Mesh(mesh[0], mesh[1], source="mesh")
    return spec.build(mesh, markers, anchors=anchors, **params)


class AnchoredBaseline:
    """A baseline driver behind the one driver protocol, with anchors as markers held at rest.

    Parameters
    ----------
    cls : type
        A :data:`facedrive.baselines.BASELINES` class.
    mesh : Mesh
    markers : (m,) int array or SurfacePoints
    anchors : (a,) int array, optional
        Vertices held at rest: appended to the markers, their positions always the rest ones.
    **params
        The baseline's own constructor keywords.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.baselines import RBFDriver
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> drv = AnchoredBaseline(RBFDriver, model.mesh(), model.landmarks[:20], anchors=np.array([0, 1]))
    >>> drv.n_markers, drv.drive(model.neutral[model.landmarks[:20]]).shape
    (20, (11248, 3))
    """

    solves_missing = False

    def __init__(self, cls, mesh, markers, *, anchors=None, **params) -> None:
        from .surface_points import SurfacePoints

        mesh = as_mesh(mesh)
        anchors = np.zeros(0, dtype=np.int64) if anchors is None else np.asarray(anchors, dtype=np.int64)
        self.name = cls.name
        self.anchors = anchors
        self.n_markers = len(markers)
        labels = markers
        if len(anchors):  # baselines know no anchors: they become markers that stay at rest
            if isinstance(markers, SurfacePoints):
                rest = SurfacePoints.from_vertices(anchors, mesh)
                width = max(markers.weights.shape[1], rest.weights.shape[1])
                weights = np.zeros((len(markers) + len(rest), width))
                weights[: len(markers), : markers.weights.shape[1]] = markers.weights
                weights[len(markers):, : rest.weights.shape[1]] = rest.weights
                labels = SurfacePoints(np.concatenate([markers.faces, rest.faces]), weights)
            else:
                labels = np.concatenate([np.asarray(markers), anchors])
        self.baseline = cls(mesh, labels, **params)
        self.mesh = self.baseline.mesh
        self._rest = self.mesh.vertices[anchors]

    @property
    def markers(self):
        """The driven markers' vertices (anchors not included)."""
        return self.baseline.markers[: self.n_markers]

    def drive(self, positions, *, missing: str = "error", out: np.ndarray | None = None) -> np.ndarray:
        """Deform the mesh so the markers reach ``positions``; (m, 3) -> (N, 3), (F, m, 3) -> (F, N, 3).

        ``missing="solve"`` is refused when a position is NaN: a baseline cannot solve it.
        """
        from .errors import real_array

        positions = real_array(positions, "positions")
        one_of(missing, ("error", "solve"), "missing")
        if not np.isfinite(positions).all():
            raise FaceDriveError(f"method: {self.name} cannot solve frames with missing markers; use "
                                 f"{DEFAULT_DRIVER}, which does")
        if len(self._rest):
            rest = np.broadcast_to(self._rest, (*positions.shape[:-2], *self._rest.shape))
            positions = np.concatenate([positions, rest], axis=-2)
        driven = self.baseline.drive(positions)
        if out is None:
            return driven
        out[...] = driven
        return out

    def __repr__(self) -> str:
        return f"AnchoredBaseline({self.name}, {self.n_markers} markers, {len(self.anchors)} anchors)"
