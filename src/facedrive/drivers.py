"""One interface for every face driver: SSLPA and the baselines it is compared with.

``make_driver(name, mesh, markers, **params)`` returns an object whose constructor did the
expensive set-up and whose ``.drive(positions)`` maps (m, 3) -> (N, 3) and
(F, m, 3) -> (F, N, 3), like :class:`facedrive.FaceDriver`.
"""

from __future__ import annotations

from .errors import FaceDriveError, one_of
from .mesh import Mesh
from .solve import FaceDriver

__all__ = ["make_driver", "driver_names"]


def _sslpa(method: str):
    def build(mesh, markers, **params):
        return FaceDriver(mesh, markers, method=method, **params)

    build.__doc__ = f"SSLPA with {method.upper()} patches (facedrive.FaceDriver(method={method!r}))."
    return build


def _registry() -> dict:
    reg = {"sslpa-lle": _sslpa("lle"), "sslpa-ltsa": _sslpa("ltsa")}
    from .baselines import BASELINES

    reg.update(BASELINES)
    return reg


def driver_names() -> list[str]:
    """Names accepted by :func:`make_driver`."""
    return list(_registry())


def make_driver(method: str, mesh, markers, **params):
    """Build a face driver by name.

    Parameters
    ----------
    method : str
        ``"sslpa-lle"``, ``"sslpa-ltsa"``, or a baseline: see :func:`driver_names`.
    mesh : Mesh or (V, F) tuple
        The neutral source face: a Mesh, or a pair of vertex (N, 3) and face (F, K) arrays.
    markers : (m,) int array or SurfacePoints
        Feature vertex indices, or points on the surface (every driver takes them; see each
        baseline for how it uses them).
    **params
        Passed to the driver's constructor (for SSLPA: dim, beta, patches, formulation, ...).

    Returns
    -------
    driver with ``.drive(positions)``

    Examples
    --------
    >>> import facedrive as fd
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> drv = fd.make_driver("sslpa-ltsa", model.mesh(), model.landmarks)
    >>> drv.drive(model.neutral[model.landmarks]).shape
    (11248, 3)
    """
    reg = _registry()
    one_of(method, tuple(reg), "method")
    if isinstance(mesh, tuple):
        if len(mesh) != 2:
            raise FaceDriveError(f"mesh: a tuple mesh must be (vertices, faces), got {len(mesh)} items")
        mesh = Mesh(mesh[0], mesh[1], source="mesh")
    return reg[method](mesh, markers, **params)
