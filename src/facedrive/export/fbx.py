"""Animation export to FBX, written by Blender's own FBX exporter run headless.

FBX is the format Maya, MotionBuilder, 3ds Max, Unity and Unreal exchange blendshape
animation in; its binary layout is proprietary, so facedrive does not write it itself: it
hands the take to Blender (``blender -b --factory-startup --python blender_fbx.py``) through a
temporary NPZ (read back with ``allow_pickle=False``) and lets Blender's exporter write the file.

What the file holds: one mesh with its polygons and UVs, in the mesh's file vertex order and
its own coordinates (the FBX geometry is the mesh's vertices; units and up axis are in the
node's transform and the file's settings: FBX's Y up and centimetres); one blend shape
channel per target, named; and one take whose blend-shape weights (DeformPercent, 0-100) are
keyed at every frame at the take's frame rate, frames 0 to F - 1. The targets are the GLB's
morph basis (:func:`facedrive.export.gltf.morph_basis`, :func:`write_fbx`) or the rig's own
shapes with a rig fit's weights (:func:`write_morph_fbx`).

Blender is found on PATH or given by path; without it (or without numpy in its Python:
Debian packages them apart) the writer refuses with a line saying how to get it. The node
holds a custom property ``facedrive`` (JSON: the vertex count and a few probe vertices), which
``facedrive blender-import-script`` uses to check the vertex order it imported.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError, one_of, positive_number
from ..files import atomic_write
from ..mesh import Mesh, as_mesh
from ._frames import _checked_frames, _checked_suffix
from .gltf import GLB_MAX_TARGETS, morph_basis

__all__ = ["FbxReport", "find_blender", "write_fbx", "write_morph_fbx", "BLENDER_INSTALL", "FBX_PROBE_VERTICES"]

#: How to get what the writer needs, as the error says it.
BLENDER_INSTALL = "apt-get install blender python3-numpy"
#: Vertices whose positions the file carries for the import script's vertex-order check.
FBX_PROBE_VERTICES = 8
#: Blender keeps names of at most 63 bytes; its first shape key is the rest shape, "Basis".
_MAX_NAME_BYTES, _BASIS = 63, "Basis"
_SCRIPT = "blender_fbx.py.txt"


@dataclass(frozen=True)
class FbxReport:
    """What :func:`write_fbx` or :func:`write_morph_fbx` wrote.

    Attributes
    ----------
    path : Path
    n_frames, n_targets, n_vertices : int
    max_error, rms_error : float
        Largest and RMS vertex distance, over all frames, between the given frames and what
        the file rebuilds (its float32 shapes and weights), in mesh units; NaN without frames.
    error_scale : float or None
        The RMS error the target count was chosen to stay below (None when none was asked).
    file_bytes : int
    seconds : float
        Wall time, Blender's start included.
    error_bound : float or None
        The largest vertex error the target count was chosen to stay below (None when the
        count was given or the shapes are a rig's).
    """

    path: Path
    n_frames: int
    n_targets: int
    n_vertices: int
    max_error: float
    rms_error: float
    error_scale: float | None
    file_bytes: int
    seconds: float
    error_bound: float | None = None


def find_blender(blender=None, *, check_numpy: bool = False) -> str:
    """The Blender executable to write FBX with: ``blender`` if given, else the one on PATH.

    Parameters
    ----------
    blender : str or Path, optional
        Its path (``--blender PATH``).
    check_numpy : bool
        Also start it once (about a second) to check that its Python imports numpy, which
        Debian's ``blender`` package does not bring (``python3-numpy``).

    Returns
    -------
    str
        The executable's path.

    Raises
    ------
    FaceDriveError
        One line naming what is missing and how to get it.

    Examples
    --------
    >>> from facedrive.export.fbx import find_blender
    >>> find_blender("/no/such/blender")
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: --blender /no/such/blender: not an executable file; FBX output needs Blender (apt-get install blender python3-numpy)
    """
    if blender is not None:
        path = Path(blender)
        if not path.is_file() or not os.access(path, os.X_OK):
            raise FaceDriveError(f"--blender {blender}: not an executable file; FBX output needs Blender "
                                 f"({BLENDER_INSTALL})")
        found = str(path)
    else:
        found = shutil.which("blender")
        if found is None:
            raise FaceDriveError(f"FBX output needs Blender, which is not on PATH: install it ({BLENDER_INSTALL}) "
                                 f"or give its path with --blender PATH")
    if check_numpy:
        try:
            run = subprocess.run([found, "-b", "--factory-startup", "--python-exit-code", "2", "--python-expr",
                                  "import numpy"], capture_output=True, text=True, timeout=120)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise FaceDriveError(f"Blender {found}: does not start ({exc})") from None
        if run.returncode != 0:
            missing = "numpy" in run.stderr + run.stdout
            raise FaceDriveError(f"Blender {found}: its Python cannot import numpy ({BLENDER_INSTALL})" if missing
                                 else f"Blender {found}: does not run ({_last_line(run)})")
    return found


def _last_line(run: subprocess.CompletedProcess) -> str:
    ours = [ln for ln in (run.stderr + run.stdout).splitlines() if ln.startswith("facedrive-fbx: error:")]
    if ours:
        return ours[-1].removeprefix("facedrive-fbx: error: ")
    lines = [ln.strip() for ln in (run.stderr + run.stdout).splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit code {run.returncode}"


def _checked_names(names, count: int) -> list[str]:
    names = [f"target_{k:02d}" for k in range(count)] if names is None else [str(n) for n in names]
    if len(names) != count:
        raise FaceDriveError(f"target_names: {len(names)} names for {count} targets")
    for name in names:
        if not name or len(name.encode("utf-8")) > _MAX_NAME_BYTES or name == _BASIS or any(
                ord(c) < 32 for c in name):
            raise FaceDriveError(f"target_names: {name!r} cannot be a Blender shape key's name (1 to "
                                 f"{_MAX_NAME_BYTES} bytes, no control characters, not {_BASIS!r})")
    if len(set(names)) != len(names):
        raise FaceDriveError(f"target_names: {next(n for n in names if names.count(n) > 1)!r} occurs twice")
    return names


def _polygon_loops(mesh: Mesh) -> dict:
    """Blender's polygon layout: corners polygon after polygon, each polygon's start and size, corner UVs."""
    used = mesh.faces >= 0
    totals = used.sum(axis=1)
    data = {"loop_vertices": mesh.faces[used], "loop_totals": totals,
            "loop_starts": np.concatenate([[0], np.cumsum(totals)[:-1]])}
    if mesh.uv is not None and mesh.face_uv is not None and mesh.face_uv.shape == mesh.faces.shape:
        data["loop_uv"] = mesh.uv[mesh.face_uv[used]]  # OBJ and Blender share the UV origin (bottom left)
    return data


def write_morph_fbx(path, mesh: Mesh, targets, weights, frame_rate: float, *, target_names=None,
                    meters_per_unit: float = 1.0, up_axis: str = "y", name: str = "facedrive", blender=None,
                    frames=None, progress=None, error_scale: float | None = None,
                    error_bound: float | None = None, started: float | None = None) -> FbxReport:
    """Write a mesh, blend shapes and their weight curves as FBX, through Blender's exporter.

    Parameters
    ----------
    path : str or Path
        Output file, ending in ``.fbx``; written atomically (Blender writes a temporary sibling).
    mesh : Mesh
        Rest shape, polygons and UVs.
    targets : (K, N, 3) array
        Shape displacements in mesh units.
    weights : (F, K) array
        Weight of each shape per frame; frame f is keyed at time ``f / frame_rate``.
    frame_rate : float
    target_names : sequence of str, optional
        Default ``target_00``, ... (at most 63 bytes each, unique, not ``"Basis"``).
    meters_per_unit : float
        0.01 for a mesh in centimetres (FBX's own unit: the node scale is then 1).
    up_axis : {"y", "z"}
        The mesh's up axis.
    name : str
        Name of the mesh, node and take.
    blender : str or Path, optional
        Blender's executable (default: ``blender`` on PATH).
    frames : (F, N, 3) array, optional
        The frames the file stands for: the report measures the file against them.
    progress : callable, optional
        ``progress(label, done, total)``.

    Returns
    -------
    FbxReport

    Raises
    ------
    FaceDriveError
        Without Blender, on bad arrays or names, or when Blender's export fails (its message).

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export.fbx import write_morph_fbx
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> lift = np.array([[[0, 0, 1.0]] * 3])
    >>> report = write_morph_fbx("/tmp/lift.fbx", mesh, lift, [[0.0], [1.0]], 24.0,
    ...                          target_names=["lift"])  # doctest: +SKIP
    >>> report.n_targets, report.n_frames  # doctest: +SKIP
    (1, 2)
    """
    started = time.perf_counter() if started is None else started
    path = Path(path)
    _checked_suffix(path, (".fbx",), "FBX file")
    mesh = as_mesh(mesh, name="mesh")
    rate = positive_number(frame_rate, "frame_rate")
    scale = positive_number(meters_per_unit, "meters_per_unit")
    one_of(up_axis, ("y", "z"), "up_axis")
    n = mesh.n_vertices
    targets = np.asarray(targets, dtype=np.float64)
    if targets.ndim != 3 or targets.shape[1:] != (n, 3) or len(targets) == 0:
        raise FaceDriveError(f"targets: expected shape (K, {n}, 3), K >= 1, for the {n}-vertex mesh, "
                             f"got {targets.shape}")
    weights = np.asarray(weights, dtype=np.float64)
    if weights.ndim != 2 or weights.shape[1] != len(targets) or len(weights) == 0:
        raise FaceDriveError(f"weights: expected shape (F, {len(targets)}) with F >= 1, got {weights.shape}")
    if not (np.isfinite(targets).all() and np.isfinite(weights).all()):
        raise FaceDriveError("targets, weights: hold NaN or infinite values")
    names = _checked_names(target_names, len(targets))
    executable = find_blender(blender)

    # Blender holds shapes as float32 absolute positions and weights as float32
    base32 = mesh.vertices.astype(np.float32)
    keys32 = (mesh.vertices[None] + targets).astype(np.float32)
    weights32 = weights.astype(np.float32)
    probe = np.unique(np.linspace(0, n - 1, min(n, FBX_PROBE_VERTICES)).round().astype(np.int64))
    probe_text = json.dumps({"vertices": n, "probe": [[int(i), *map(float, mesh.vertices[i])] for i in probe]})
    with tempfile.TemporaryDirectory(prefix="facedrive-fbx-") as scratch:
        take_file = Path(scratch) / "take.npz"
        np.savez(take_file, vertices=mesh.vertices, keys=keys32, weights=weights32, names=np.array(names),
                 frame_rate=rate, meters_per_unit=scale, up_axis=up_axis, name=str(name), probe=probe_text,
                 **_polygon_loops(mesh))
        if progress is not None:
            progress("FBX: Blender", 1, 2)

        def export(tmp: Path) -> None:
            with resources.as_file(resources.files("facedrive") / "export" / _SCRIPT) as script:
                run = subprocess.run([executable, "-b", "--factory-startup", "--python-exit-code", "2", "--python",
                                      str(script), "--", str(take_file), os.path.abspath(tmp)],  # Blender runs in scratch
                                     capture_output=True, text=True, cwd=scratch)
            if run.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
                why = _last_line(run)
                hint = f" ({BLENDER_INSTALL})" if "numpy" in why else ""
                raise FaceDriveError(f"{path}: Blender's FBX export failed: {why}{hint}")

        atomic_write(path, export)
    if progress is not None:
        progress("FBX: written", 2, 2)
    max_error = rms_error = float("nan")
    if frames is not None:
        frames = _checked_frames(mesh, frames)
        rebuilt = base32[None].astype(np.float64) + np.tensordot(weights32.astype(np.float64),
                                                                 (keys32 - base32[None]).astype(np.float64), axes=1)
        distance = np.sqrt(((rebuilt - frames) ** 2).sum(axis=2))
        max_error, rms_error = float(distance.max()), float(np.sqrt((distance**2).mean()))
    return FbxReport(path, len(weights), len(targets), n, max_error, rms_error, error_scale, path.stat().st_size,
                     time.perf_counter() - started, error_bound)


def write_fbx(path, mesh: Mesh, frames, frame_rate: float, *, targets: int | None = None,
              max_targets: int = GLB_MAX_TARGETS, error_scale: float | None = None, max_error: float | None = None,
              meters_per_unit: float = 1.0,
              up_axis: str = "y", name: str = "facedrive", blender=None, progress=None) -> FbxReport:
    """Write a driven take as FBX with the GLB's morph basis as blend shapes (see the module notes).

    Parameters
    ----------
    path : str or Path
        Ending in ``.fbx``.
    mesh : Mesh
    frames : (F, N, 3) array
    frame_rate : float
    targets, max_targets, error_scale, max_error
        The basis's target count, as for :func:`facedrive.export.write_glb` (by default the
        smallest count whose largest vertex error is at most 1 mm; FBX stores float32).
    meters_per_unit, up_axis, name, blender, progress
        As for :func:`write_morph_fbx`.

    Returns
    -------
    FbxReport
        With the file's error against ``frames``.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export.fbx import write_fbx
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> frames = mesh.vertices + np.linspace(0, 1, 5)[:, None, None] * [0, 0, 1]
    >>> report = write_fbx("/tmp/tri.fbx", mesh, frames, 25.0)  # doctest: +SKIP
    >>> report.n_targets, report.max_error < 1e-4  # doctest: +SKIP
    (2, True)
    """
    started = time.perf_counter()
    path = Path(path)
    _checked_suffix(path, (".fbx",), "FBX file")
    mesh = as_mesh(mesh, name="mesh")
    frames = _checked_frames(mesh, frames)
    find_blender(blender)  # before the basis is computed
    basis = morph_basis(mesh, frames, targets=targets, max_targets=max_targets, error_scale=error_scale,
                        max_error=max_error, meters_per_unit=meters_per_unit)
    return write_morph_fbx(path, mesh, basis.targets, basis.weights, frame_rate, target_names=basis.names,
                           meters_per_unit=meters_per_unit, up_axis=up_axis, name=name, blender=blender,
                           frames=frames, progress=progress, error_scale=basis.error_scale,
                           error_bound=basis.max_error, started=started)
