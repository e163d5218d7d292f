"""The drivers an experiment compares, by name and parameters, and one measured drive."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["sslpa_defaults", "sslpa_configuration", "MethodSpec", "sslpa_methods", "DrivenFace", "drive_rms"]


def sslpa_defaults() -> dict:
    """FaceDriver's library defaults that define an SSLPA configuration.

    Read from FaceDriver's parameter groups, so the report names whatever the library currently uses.

    Returns
    -------
    dict
        ``method, dim, beta, patches, k, reg, formulation``.
    """
    from ..solve import Formulation, PatchModel

    model, problem = PatchModel(), Formulation()
    return {"method": model.method, "dim": model.dim, "beta": problem.beta, "patches": model.patches, "k": model.k,
            "reg": model.reg, "formulation": problem.unknowns}


def sslpa_configuration(method: str | None = None, **overrides) -> str:
    """One line naming an SSLPA configuration, defaults filled in.

    Examples
    --------
    >>> sslpa_configuration("lle")  # doctest: +SKIP
    'LLE patches (reg 0.001), face-ring patches, beta 10, displacement formulation'
    """
    cfg = dict(sslpa_defaults(), **overrides)
    if method is not None:
        cfg["method"] = method
    model = f"LTSA patches, d = {cfg['dim']}" if cfg["method"] == "ltsa" else f"LLE patches (reg {cfg['reg']:g})"
    patch = cfg["patches"] if cfg["patches"] != "k-ring" else f"{cfg['k']}-ring"
    return f"{model}, {patch} patches, beta {cfg['beta']:g}, {cfg['formulation']} formulation"


@dataclass(frozen=True)
class MethodSpec:
    """A driver by name with parameters, under a label for tables and plots.

    Attributes
    ----------
    label : str
    driver : str
        A :func:`facedrive.drivers.driver_names` entry.
    params : tuple of (name, value)
        Constructor parameters beyond the defaults.
    """

    label: str
    driver: str
    params: tuple = ()

    @property
    def is_sslpa(self) -> bool:
        return self.driver.startswith("sslpa-")

    def build(self, mesh, markers, *, fast: bool = True):
        """Set the driver up. ``fast`` skips SSLPA's N x m operator (same answer, cheaper set-up)."""
        from ..drivers import make_driver

        params = dict(self.params)
        if fast and self.is_sslpa:
            params.setdefault("operator", False)
        return make_driver(self.driver, mesh, markers, **params)


def sslpa_methods(**params) -> list[MethodSpec]:
    """SSLPA with LLE and with LTSA patches, library defaults except ``params``."""
    extra = tuple(sorted(params.items()))
    return [MethodSpec("sslpa-lle", "sslpa-lle", extra), MethodSpec("sslpa-ltsa", "sslpa-ltsa", extra)]


@dataclass(frozen=True)
class DrivenFace:
    """What :func:`drive_rms` measured: the RMS, the driven face and the per-vertex error.

    Attributes
    ----------
    rms : float
        ``sqrt(||X - X*||_F^2 / N)`` in cm.
    result : (N, 3) array
    per_vertex : (N,) array
    """

    rms: float
    result: np.ndarray
    per_vertex: np.ndarray


def drive_rms(spec: MethodSpec, mesh, markers, target) -> DrivenFace:
    """Drive ``mesh`` to ``target`` at ``markers`` and measure the error against ``target``.

    Parameters
    ----------
    spec : MethodSpec
    mesh : Mesh
        The neutral source.
    markers : (m,) int array
    target : (N, 3) array
        The true target face; the motion data are its rows at ``markers``.

    Returns
    -------
    DrivenFace
    """
    from ..solve import rms

    driver = spec.build(mesh, markers)
    result = driver.drive(target[markers])
    return DrivenFace(rms(result, target), result, np.linalg.norm(result - target, axis=1))
