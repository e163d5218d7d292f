"""USD point cache: every driven frame exactly, as time samples of one mesh's points.

Written with Pixar's official ``usd-core`` wheel (``pip install "facedrive[usd]"``): a
``UsdGeomMesh`` at ``/<name>/face`` with the mesh's polygons (quads stay quads), its UVs as
the face-varying primvar ``st`` and ``points`` (and ``extent``) sampled at time codes
``0 .. F-1``; the stage's ``timeCodesPerSecond`` and ``framesPerSecond`` are the take's frame
rate, its start and end time codes the take's range, ``metersPerUnit`` and ``upAxis`` the
mesh's. ``.usdc`` is the binary crate format, ``.usda`` text. Points are in file order.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError, one_of, positive_number
from ..files import atomic_write
from ..mesh import Mesh, as_mesh
from ._frames import _checked_frames, _checked_suffix

__all__ = ["USD_SUFFIXES", "UsdReport", "write_usd", "read_usd", "usd_available"]

#: Point-cache formats :func:`write_usd` writes.
USD_SUFFIXES = (".usdc", ".usda")
_UP_AXES = ("y", "z")


@dataclass(frozen=True)
class UsdReport:
    """What :func:`write_usd` wrote: path, frame count, bytes and seconds."""

    path: Path
    n_frames: int
    file_bytes: int
    seconds: float


def usd_available() -> bool:
    """Whether Pixar's ``usd-core`` (the ``pxr`` package) can be imported."""
    try:
        import pxr  # noqa: F401
    except ImportError:
        return False
    return True


def _pxr():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    except ImportError:
        raise FaceDriveError(
            "USD output needs Pixar's usd-core package: pip install \"facedrive[usd]\" (or pip install usd-core)"
        ) from None
    return Gf, Sdf, Usd, UsdGeom, Vt


def write_usd(path, mesh: Mesh, frames, frame_rate: float, *, meters_per_unit: float = 0.01, up_axis: str = "y",
              name: str = "facedrive", progress=None) -> UsdReport:
    """Write an animation as a time-sampled USD point cache (``.usdc`` or ``.usda``).

    Parameters
    ----------
    path : str or Path
        Output file ending in ``.usdc`` or ``.usda``; written atomically.
    mesh : Mesh
        Polygons and UVs.
    frames : (F, N, 3) array
        Vertex positions of each frame, in file order; an (N, 3) array is one frame.
    frame_rate : float
        Frames per second: the stage's ``timeCodesPerSecond`` and ``framesPerSecond``.
    meters_per_unit : float
        The stage's ``metersPerUnit`` (0.01: the mesh is in centimetres).
    up_axis : {"y", "z"}
    name : str
        Name of the root prim (made a valid USD identifier).
    progress : callable, optional
        ``progress(label, done, total)`` every few frames.

    Returns
    -------
    UsdReport

    Raises
    ------
    FaceDriveError
        Without usd-core, on a wrong suffix, bad frames or a bad rate, scale or axis.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export import write_usd
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> frames = mesh.vertices + np.linspace(0, 1, 4)[:, None, None] * [0, 0, 1]
    >>> write_usd("/tmp/tri.usda", mesh, frames, 24.0).n_frames  # doctest: +SKIP
    4
    """
    started = time.perf_counter()
    path = Path(path)
    _checked_suffix(path, USD_SUFFIXES, "USD point cache")
    mesh = as_mesh(mesh, name="mesh")
    frames = _checked_frames(mesh, frames)
    rate = positive_number(frame_rate, "frame_rate")
    scale = positive_number(meters_per_unit, "meters_per_unit")
    axis = one_of(up_axis, _UP_AXES, "up_axis")
    Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
    root_name = "".join(c if c.isalnum() or c == "_" else "_" for c in str(name)) or "facedrive"
    if root_name[0].isdigit():
        root_name = "_" + root_name
    frames32 = np.ascontiguousarray(frames, dtype=np.float32)
    valid = mesh.faces >= 0
    counts = valid.sum(axis=1).astype(np.int32)
    indices = mesh.faces[valid].astype(np.int32)

    def write(tmp: Path) -> None:
        # USD picks the format from the suffix: the temporary name keeps it
        layer_path = tmp.with_name(tmp.name + path.suffix)
        stage = Usd.Stage.CreateNew(str(layer_path))
        stage.SetTimeCodesPerSecond(rate)
        stage.SetFramesPerSecond(rate)
        stage.SetStartTimeCode(0)
        stage.SetEndTimeCode(len(frames32) - 1)
        UsdGeom.SetStageMetersPerUnit(stage, scale)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if axis == "y" else UsdGeom.Tokens.z)
        root = UsdGeom.Xform.Define(stage, f"/{root_name}")
        stage.SetDefaultPrim(root.GetPrim())
        face = UsdGeom.Mesh.Define(stage, f"/{root_name}/face")
        face.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        face.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts))
        face.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices))
        if mesh.uv is not None and mesh.face_uv is not None:
            st = UsdGeom.PrimvarsAPI(face).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                         UsdGeom.Tokens.faceVarying)
            st.Set(Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(mesh.uv, dtype=np.float32)))
            st.SetIndices(Vt.IntArray.FromNumpy(mesh.face_uv[valid].astype(np.int32)))
        points, extent = face.CreatePointsAttr(), face.CreateExtentAttr()
        lows, highs = frames32.min(axis=1), frames32.max(axis=1)
        step = max(1, len(frames32) // 20)
        for f in range(len(frames32)):  # one time sample a frame: USD's own unit of work
            points.Set(Vt.Vec3fArray.FromNumpy(frames32[f]), f)
            extent.Set(Vt.Vec3fArray.FromNumpy(np.stack([lows[f], highs[f]])), f)
            if progress is not None and (f % step == 0 or f == len(frames32) - 1):
                progress("USD: time samples", f + 1, len(frames32))
        stage.GetRootLayer().Save()
        layer_path.replace(tmp)

    atomic_write(path, write)
    return UsdReport(path, len(frames32), path.stat().st_size, time.perf_counter() - started)


def read_usd(path):
    """Read a point cache written by :func:`write_usd` with usd-core's own reader.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    frames : (F, N, 3) float32
        The points at every time code from start to end.
    frame_rate : float
        The stage's ``timeCodesPerSecond``.

    Raises
    ------
    FaceDriveError
        Without usd-core, or if the file is missing or holds no mesh with points.

    Examples
    --------
    >>> from facedrive.export import read_usd
    >>> frames, rate = read_usd("/tmp/tri.usda")  # doctest: +SKIP
    """
    path = Path(path)
    if not path.is_file():
        raise FaceDriveError(f"{path}: no such file")
    _, _, Usd, UsdGeom, _ = _pxr()
    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise FaceDriveError(f"{path}: not a USD file")
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    if not meshes:
        raise FaceDriveError(f"{path}: holds no mesh")
    points = meshes[0].GetPointsAttr()
    start, end = int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode())
    frames = np.stack([np.asarray(points.Get(t), dtype=np.float32) for t in range(start, end + 1)])
    return frames, float(stage.GetTimeCodesPerSecond())
