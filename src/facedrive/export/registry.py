"""The one registry of animation outputs: an output path's suffix -> its writer (trimesh's exporter style).

Each entry says what the output is (the command line's ``-o`` help is made from it), whether
its frames can be streamed (a :class:`~facedrive.export.stream.FrameWriter` that takes them
as they are driven) and, for outputs that need the whole take at once (a GLB's morph basis,
a rig fit's weights table), the in-memory writer. A whole take written to a streamable
output is that stream writer fed once, so each format has one writer.

``"folder"`` is the key of an output without a suffix: one OBJ or PLY file per frame.
Another format joins with one entry here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError, one_of
from ..mesh import Mesh
from .stream import FrameFolderWriter, FrameWriter, NpzFrameWriter, RawFrameWriter

__all__ = ["OutputWriter", "OUTPUT_WRITERS", "FOLDER", "output_writer", "open_frame_writer", "write_animation",
           "METERS_PER_UNIT", "CURVES_LAYOUTS"]

#: Key of a folder of per-frame files.
FOLDER = "folder"
#: Metres per mesh unit: the scale a GLB's node and a USD stage declare.
METERS_PER_UNIT = {"mm": 0.001, "cm": 0.01, "m": 1.0}


def _usd_writer(path, mesh, n_frames, frame_rate, *, units="cm", up_axis="y", **_):
    from .usd import UsdFrameWriter

    return UsdFrameWriter(path, mesh, n_frames, frame_rate, meters_per_unit=METERS_PER_UNIT[units], up_axis=up_axis)


def _folder_writer(path, mesh, n_frames, frame_rate, *, frame_format="obj", **_):
    return FrameFolderWriter(path, mesh, n_frames, frame_rate, suffix="." + (frame_format or "obj"))


def _npz_writer(path, mesh, n_frames, frame_rate, **_):
    return NpzFrameWriter(path, mesh, n_frames, frame_rate)


def _raw_writer(path, mesh, n_frames, frame_rate, **_):
    return RawFrameWriter(path, mesh, n_frames, frame_rate)


def _basis_line(report, cap: int, glb_targets, units: str) -> str:
    """How the morph basis's target count was chosen, for the GLB's and the FBX's report line."""
    if glb_targets is not None:
        return "as asked"
    bound = report.error_bound
    if report.n_targets >= cap and ((bound is not None and report.max_error > bound) or (
            report.error_scale is not None and report.rms_error > report.error_scale)):
        return f"stopped at the cap of {cap} targets, above the asked error; raise --glb-max-targets for more"
    asked = [] if bound is None else [f"largest error at most {bound:.4g} {units}"]
    if report.error_scale is not None:
        asked.append(f"RMS at most {report.error_scale:.4g} {units}")
    return ", ".join(asked) or "every mode up to the cap"


def _glb(path, mesh, frames, frame_rate, *, units="cm", rig=None, glb_targets=None, glb_max_targets=None,
         glb_error_scale=None, glb_max_error=None, glb_encoding=None, progress=None, **_) -> list[str]:
    from .gltf import GLB_MAX_TARGETS, write_glb, write_morph_glb

    scale, encoding = METERS_PER_UNIT[units], glb_encoding or "quantized"
    lines = []
    if rig is not None:
        from .rig import fit_rig

        fit = fit_rig(rig, mesh, frames)
        lines.append(_rig_line(fit, rig, units))
        report = write_morph_glb(path, mesh, rig.deltas, fit.weights, frame_rate, target_names=rig.names,
                                 encoding=encoding, meters_per_unit=scale, progress=progress)
        lines.append(f"GLB: {report.n_targets} rig targets, {report.file_bytes / 1e6:.2f} MB in {report.seconds:.2f} s")
        return lines
    cap = GLB_MAX_TARGETS if glb_max_targets is None else glb_max_targets
    report = write_glb(path, mesh, frames, frame_rate, targets=glb_targets, max_targets=cap,
                       error_scale=glb_error_scale, max_error=glb_max_error, encoding=encoding,
                       meters_per_unit=scale, progress=progress)
    chosen = _basis_line(report, cap, glb_targets, units)
    lines.append(f"GLB: {report.n_targets} morph targets ({chosen}), {report.encoding}, "
                 f"{report.file_bytes / 1e6:.2f} MB in {report.seconds:.2f} s; error against the exact frames: RMS "
                 f"{report.rms_error:.4g} {units}, largest {report.max_error:.4g} {units}")
    return lines


def _rig_line(fit, rig, units: str) -> str:
    return (f"rig fit: {len(rig.names)} shapes, {fit.iterations} iterations in {fit.seconds:.2f} s; error against "
            f"the driven frames: RMS {fit.rms_error:.4g} {units}, largest {fit.max_error:.4g} {units}")


#: Layouts of a rig's weights CSV (``--curves``): facedrive's own (frame, time, one column a shape) or Live Link
#: Face's (ARKit's 52 curves; :mod:`facedrive.export.livelink`).
CURVES_LAYOUTS = ("weights", "livelink")


def _weights_csv(path, mesh, frames, frame_rate, *, units="cm", rig=None, curves="weights", curves_map=None,
                 rig_source="rig", head_rotations=None, **_) -> list[str]:
    from .rig import fit_rig, write_weights_csv

    if rig is None:
        raise FaceDriveError(f"-o {path}: a weights table needs --rig RIG.npz")
    fit = fit_rig(rig, mesh, frames)
    lines = [_rig_line(fit, rig, units)]
    if curves == "livelink":
        from .livelink import read_curves_map, write_livelink_csv

        overrides = read_curves_map(curves_map) if curves_map else None
        mapping = write_livelink_csv(path, fit.weights, rig.names, frame_rate, overrides=overrides, source=rig_source,
                                     head=head_rotations)
        if head_rotations is None:
            head = "head columns 0 (the take was not stabilised: no head motion known)"
        else:
            posed = int(np.isfinite(head_rotations).all(axis=(1, 2)).sum())
            head = f"head yaw/pitch/roll from the stabilisation ({posed} of {len(head_rotations)} frames posed)"
        lines.append(f"Live Link Face CSV: {len(mapping.sources)} of 52 ARKit curves from {len(rig.names)} rig shapes; "
                     f"{head}; eye rotation columns 0 (markers do not track the eyeballs)")
    else:
        write_weights_csv(path, fit, frame_rate)
    return lines


def _fbx(path, mesh, frames, frame_rate, *, units="cm", up_axis="y", rig=None, glb_targets=None,
         glb_max_targets=None, glb_error_scale=None, glb_max_error=None, blender=None, progress=None,
         **_) -> list[str]:
    from .fbx import write_fbx, write_morph_fbx
    from .gltf import GLB_MAX_TARGETS

    scale = METERS_PER_UNIT[units]
    if rig is not None:
        from .rig import fit_rig

        fit = fit_rig(rig, mesh, frames)
        report = write_morph_fbx(path, mesh, rig.deltas, fit.weights, frame_rate, target_names=rig.names,
                                 meters_per_unit=scale, up_axis=up_axis, blender=blender, progress=progress)
        return [_rig_line(fit, rig, units),
                f"FBX: {report.n_targets} rig blend shapes, {report.file_bytes / 1e6:.2f} MB in {report.seconds:.2f} s"]
    cap = GLB_MAX_TARGETS if glb_max_targets is None else glb_max_targets
    report = write_fbx(path, mesh, frames, frame_rate, targets=glb_targets, max_targets=cap,
                       error_scale=glb_error_scale, max_error=glb_max_error, meters_per_unit=scale, up_axis=up_axis,
                       blender=blender, progress=progress)
    return [f"FBX: {report.n_targets} blend shapes (the GLB's basis; "
            f"{_basis_line(report, cap, glb_targets, units)}), {report.file_bytes / 1e6:.2f} MB in "
            f"{report.seconds:.2f} s; error against the exact frames: RMS {report.rms_error:.4g} {units}, "
            f"largest {report.max_error:.4g} {units}"]


@dataclass(frozen=True)
class OutputWriter:
    """One kind of animation output.

    Attributes
    ----------
    key : str
        The suffix (``".glb"``) or :data:`FOLDER`.
    help : str
        What it is (the command line's ``-o`` help).
    stream : callable or None
        ``stream(path, mesh, n_frames, frame_rate, **options) -> FrameWriter``.
    whole : callable or None
        ``whole(path, mesh, frames, frame_rate, **options) -> list of str`` (summary lines)
        for an output that needs every frame at once.
    rig : bool
        Whether it writes a rig fit (``--rig``) when one is given.
    """

    key: str
    help: str
    stream: object = None
    whole: object = None
    rig: bool = False

    @property
    def streams(self) -> bool:
        return self.stream is not None


#: Output kind -> writer: the one table every output check, help and write goes through.
OUTPUT_WRITERS = {w.key: w for w in (
    OutputWriter(".glb", "glTF 2.0 binary with morph targets (the rig's with --rig)", whole=_glb, rig=True),
    OutputWriter(".usdc", "USD point cache (binary)", stream=_usd_writer),
    OutputWriter(".usda", "USD point cache (text)", stream=_usd_writer),
    OutputWriter(".npz", "NPZ point cache", stream=_npz_writer),
    OutputWriter(".raw", "raw float32 point cache with a JSON header (memory-mappable)", stream=_raw_writer),
    OutputWriter(".fbx", "FBX with blend shapes and their curves, written by Blender (the rig's with --rig)",
                 whole=_fbx, rig=True),
    OutputWriter(".csv", "rig weight curves (needs --rig; --curves livelink: Live Link Face's layout)",
                 whole=_weights_csv, rig=True),
    OutputWriter(FOLDER, "one OBJ or PLY file per frame", stream=_folder_writer),
)}


def output_writer(path, *, option: str = "-o") -> OutputWriter:
    """The registry entry for an output path: by its suffix, or :data:`FOLDER` for none (or a folder).

    Examples
    --------
    >>> output_writer("take.glb").key, output_writer("frames").key
    ('.glb', 'folder')
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in OUTPUT_WRITERS:
        return OUTPUT_WRITERS[suffix]
    if suffix == "" or path.is_dir():
        return OUTPUT_WRITERS[FOLDER]
    kinds = ", ".join(f"OUT{k}" for k in OUTPUT_WRITERS if k != FOLDER)
    raise FaceDriveError(f"{option} {path}: unknown output '{suffix}'; use {kinds} or a folder for per-frame files")


def open_frame_writer(path, mesh: Mesh, n_frames: int, frame_rate: float, *, frame_format: str = "obj",
                      units: str = "cm", up_axis: str = "y") -> FrameWriter:
    """The frame writer for an output path: ``.npz``, ``.raw`` and USD point caches, anything else a folder.

    Parameters
    ----------
    path : str or Path
    mesh : Mesh
    n_frames : int
    frame_rate : float
    frame_format : {"obj", "ply"}
        Per-frame file format in a folder.
    units, up_axis
        The mesh's units and up axis (a USD stage declares them).

    Returns
    -------
    FrameWriter

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from facedrive import Mesh
    >>> tri = Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> writer = open_frame_writer(pathlib.Path(tempfile.mkdtemp()) / "a.npz", tri, 1, 30.0)
    >>> type(writer).__name__
    'NpzFrameWriter'
    >>> writer.abort()   # nothing written: no file left behind
    """
    one_of(units, tuple(METERS_PER_UNIT), "units")
    kind = output_writer(path, option="path")
    if not kind.streams:
        streamed = ", ".join(f"OUT{k}" for k, w in OUTPUT_WRITERS.items() if w.streams and k != FOLDER)
        raise FaceDriveError(f"{path}: cannot stream frames to '{kind.key}'; use {streamed} or a folder")
    return kind.stream(path, mesh, n_frames, frame_rate, frame_format=frame_format, units=units, up_axis=up_axis)


def write_animation(path, mesh: Mesh, frames, frame_rate: float, **options) -> list[str]:
    """Write a whole driven take to ``path``, by its registry entry.

    A streamable output is its stream writer fed once; a GLB or a weights table goes through
    its whole-take writer.

    Parameters
    ----------
    path : str or Path
    mesh : Mesh
    frames : (F, N, 3) array
    frame_rate : float
    **options
        ``units``, ``up_axis``, ``frame_format``, ``rig``, ``glb_targets``,
        ``glb_max_targets``, ``glb_error_scale``, ``glb_encoding``, ``blender`` (FBX),
        ``curves``, ``curves_map``, ``rig_source`` (a weights CSV), ``progress``.

    Returns
    -------
    list of str
        Summary lines (sizes in MB, times in s, errors in the mesh's units).

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from facedrive import Mesh
    >>> tri = Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "a.npz"
    >>> write_animation(path, tri, np.zeros((3, 3, 3)), 30.0)[0].startswith("NPZ point cache")
    True
    """
    import time

    kind = output_writer(path, option="path")
    if kind.whole is not None:
        return kind.whole(path, mesh, frames, frame_rate, **options)
    started = time.perf_counter()
    stream_options = {k: options[k] for k in ("frame_format", "units", "up_axis") if k in options}
    with open_frame_writer(path, mesh, len(frames), frame_rate, **stream_options) as writer:
        writer.write(frames)
    size = sum(p.stat().st_size for p in Path(path).iterdir()) if Path(path).is_dir() else Path(path).stat().st_size
    return [f"{kind.help}: {size / 1e6:.2f} MB in {time.perf_counter() - started:.2f} s (every frame exact)"]
