"""Fit a driven take to the user's own blendshape rig: bounded weights for every frame at once.

A rig is K named blendshape deltas ``B_k`` (K, N, 3) of the animated mesh. For each frame
the weights solve the box-constrained least-squares problem

    min_w || sum_k w_k B_k - (X_f - base) ||^2   subject to  0 <= w_k <= 1,

all frames in one batched solve: the K x K normal matrix ``G = B^T B`` and the right-hand
sides ``C = D B`` (one (F, 3N) x (3N, K) product) are formed once, then an accelerated
projected gradient (FISTA with adaptive restart) runs on the (F, K) weight block, every
iteration one (F, K) x (K, K) product. The columns are first scaled to unit norm (a
diagonal scaling keeps the box a box) so the iteration count follows the rig's conditioning,
not its units. It stops when the projected-gradient optimality measure of every frame is
below ``tolerance`` times its right-hand side, and the report says how far it got.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError, positive_int, positive_number
from ..files import atomic_write
from ..limits import load_npz
from ..mesh import Mesh, as_mesh
from ._frames import _checked_frames, _checked_suffix

__all__ = ["Rig", "RigFit", "load_rig", "fit_rig", "write_weights_csv"]


@dataclass(frozen=True)
class Rig:
    """Named blendshape deltas of one mesh.

    Attributes
    ----------
    names : tuple of str
    deltas : (K, N, 3) float64
        Displacement of each shape at weight 1, in mesh units.
    source : str
    """

    names: tuple[str, ...]
    deltas: np.ndarray
    source: str = "<array>"


@dataclass(frozen=True)
class RigFit:
    """The weights of a rig fit and how well they rebuild the driven frames.

    Attributes
    ----------
    rig : Rig
    weights : (F, K) float64
        In [0, 1].
    rms_per_frame : (F,) float64
        RMS vertex distance between ``base + weights @ deltas`` and each driven frame.
    max_error : float
        Largest vertex distance over all frames.
    rms_error : float
        RMS vertex distance over all frames.
    iterations : int
    optimality : float
        Largest relative projected-gradient norm left over all frames (0 at the optimum).
    seconds : float
    """

    rig: Rig
    weights: np.ndarray
    rms_per_frame: np.ndarray
    max_error: float
    rms_error: float
    iterations: int
    optimality: float
    seconds: float


def _checked_rig(names, deltas, n_vertices: int, source: str) -> Rig:
    try:
        deltas = np.asarray(deltas, dtype=np.float64)
    except (TypeError, ValueError):
        raise FaceDriveError(f"{source}: deltas is not a numeric array") from None
    if deltas.ndim != 3 or deltas.shape[1:] != (n_vertices, 3) or len(deltas) == 0:
        raise FaceDriveError(f"{source}: deltas must have shape (K, {n_vertices}, 3) for the {n_vertices}-vertex mesh, "
                             f"got {deltas.shape}")
    if not np.isfinite(deltas).all():
        raise FaceDriveError(f"{source}: deltas hold NaN or infinite values")
    names = tuple(str(n) for n in np.asarray(names).ravel())
    if len(names) != len(deltas):
        raise FaceDriveError(f"{source}: {len(names)} names for {len(deltas)} shapes")
    if len(set(names)) != len(names):
        duplicate = next(n for n in names if names.count(n) > 1)
        raise FaceDriveError(f"{source}: the shape name {duplicate!r} occurs more than once")
    flat = deltas.reshape(len(deltas), -1)
    empty = np.flatnonzero(~np.any(flat != 0, axis=1))
    if len(empty):
        raise FaceDriveError(f"{source}: shape {names[empty[0]]!r} moves no vertex")
    return Rig(names, deltas, source)


def load_rig(path, n_vertices: int) -> Rig:
    """Read a rig: an NPZ with ``names`` (K,) and ``deltas`` (K, N, 3).

    Parameters
    ----------
    path : str or Path
    n_vertices : int
        The animated mesh's vertex count; the deltas must match it.

    Returns
    -------
    Rig

    Raises
    ------
    FaceDriveError
        On a missing or unreadable file, missing arrays, a shape mismatch, duplicate names or
        a shape that moves nothing.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.export import load_rig
    >>> np.savez("/tmp/rig.npz", names=["lift"], deltas=np.ones((1, 3, 3)))
    >>> load_rig("/tmp/rig.npz", 3).names
    ('lift',)
    """
    path = Path(path)
    n = positive_int(n_vertices, "n_vertices")
    if not path.is_file():
        raise FaceDriveError(f"--rig {path}: no such file")
    data = load_npz(path, f"--rig {path}")
    missing = [k for k in ("names", "deltas") if k not in data]
    if missing:
        raise FaceDriveError(f"--rig {path}: lacks the array {missing[0]!r} (needs names and deltas)")
    names, deltas = data["names"], data["deltas"]
    return _checked_rig(names, deltas, n, f"--rig {path}")


def fit_rig(rig: Rig, mesh: Mesh, frames, *, tolerance: float = 1e-6, max_iterations: int = 20000) -> RigFit:
    """Bounded weights in [0, 1] of a rig for every driven frame, in one batched solve.

    Parameters
    ----------
    rig : Rig
    mesh : Mesh
        The base shape the deltas apply to.
    frames : (F, N, 3) array
        Driven frames.
    tolerance : float
        Stop when every frame's projected gradient is below this times its right-hand side.
    max_iterations : int

    Returns
    -------
    RigFit

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export import Rig, fit_rig
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> rig = Rig(("up", "out"), np.array([[[0, 0, 1.0]] * 3, [[1.0, 0, 0]] * 3]))
    >>> frames = mesh.vertices + np.array([[0.25, 0, 0.5], [2.0, 0, -1.0]])[:, None, :]
    >>> fit_rig(rig, mesh, frames).weights.round(3)  # the second frame is clipped to the box
    array([[0.5 , 0.25],
           [0.  , 1.  ]])
    """
    started = time.perf_counter()
    mesh = as_mesh(mesh, name="mesh")
    frames = _checked_frames(mesh, frames)
    if not isinstance(rig, Rig):
        raise FaceDriveError(f"rig: expected a facedrive.export.Rig, got {type(rig).__name__}")
    rig = _checked_rig(rig.names, rig.deltas, mesh.n_vertices, rig.source)
    tol = positive_number(tolerance, "tolerance")
    cap = positive_int(max_iterations, "max_iterations")
    f, k = len(frames), len(rig.names)
    basis = rig.deltas.reshape(k, -1)  # (K, 3N)
    displacements = (frames - mesh.vertices).reshape(f, -1)
    norms = np.linalg.norm(basis, axis=1)
    scaled = basis / norms[:, None]  # unit columns; the box [0, 1] becomes [0, norm_k]
    gram = scaled @ scaled.T  # (K, K)
    rhs = displacements @ scaled.T  # (F, K), the one large product
    upper = norms[None, :]
    step = 1.0 / float(np.linalg.eigvalsh(gram)[-1])
    u = np.clip(rhs * step, 0.0, upper)  # a feasible start
    y, t = u.copy(), 1.0
    scale = np.maximum(np.linalg.norm(rhs, axis=1), 1e-300)
    optimality, iterations = np.inf, 0
    for iterations in range(1, cap + 1):  # iterations over the whole (F, K) block, not frames
        gradient = y @ gram - rhs
        new_u = np.clip(y - step * gradient, 0.0, upper)
        if iterations % 25 == 0 or iterations == cap:
            # projected-gradient optimality at new_u, relative to each frame's right-hand side
            residual_gradient = new_u @ gram - rhs
            projected = new_u - np.clip(new_u - residual_gradient, 0.0, upper)
            optimality = float((np.linalg.norm(projected, axis=1) / scale).max())
            if optimality <= tol:
                u = new_u
                break
        new_t = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t * t))
        momentum = (t - 1.0) / new_t
        # adaptive restart (O'Donoghue and Candes): drop the momentum of frames moving uphill
        uphill = ((y - new_u) * (new_u - u)).sum(axis=1, keepdims=True) > 0
        y = new_u + np.where(uphill, 0.0, momentum) * (new_u - u)
        u, t = new_u, new_t
    weights = np.clip(u / upper, 0.0, 1.0)
    rebuilt = weights @ basis
    distance = np.sqrt(((rebuilt - displacements).reshape(f, -1, 3) ** 2).sum(axis=2))
    rms_per_frame = np.sqrt((distance**2).mean(axis=1))
    return RigFit(rig, weights, rms_per_frame, float(distance.max()), float(np.sqrt((distance**2).mean())),
                  iterations, optimality, time.perf_counter() - started)


def _csv_field(text: str) -> str:
    return '"' + text.replace('"', '""') + '"' if any(c in text for c in ',"\n') else text


def write_weights_csv(path, fit: RigFit, frame_rate: float) -> Path:
    """Write a rig fit's weight curves as CSV: ``frame,time_s,<name>,...`` one row a frame.

    Parameters
    ----------
    path : str or Path
        Ending in ``.csv``; written atomically.
    fit : RigFit
    frame_rate : float

    Returns
    -------
    Path

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export import Rig, fit_rig, write_weights_csv
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> fit = fit_rig(Rig(("up",), np.array([[[0, 0, 1.0]] * 3])), mesh, mesh.vertices + [0, 0, 0.5])
    >>> print(write_weights_csv("/tmp/w.csv", fit, 24.0).read_text())
    frame,time_s,up
    0,0.000000,0.500000
    <BLANKLINE>
    """
    path = Path(path)
    _checked_suffix(path, (".csv",), "weights table")
    rate = positive_number(frame_rate, "frame_rate")
    f = len(fit.weights)
    table = np.column_stack([np.arange(f), np.arange(f) / rate, fit.weights])
    header = ",".join(_csv_field(name) for name in ["frame", "time_s", *fit.rig.names])
    row = "%d,%.6f" + ",%.6f" * len(fit.rig.names) + "\n"
    text = header + "\n" + (row * f) % tuple(table.ravel())
    atomic_write(path, lambda tmp: tmp.write_text(text))
    return path
