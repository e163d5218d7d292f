"""USD point cache: every driven frame exactly, as time samples of one mesh's points.

Written with Pixar's official ``usd-core`` wheel (``pip install "facedrive[usd]"``): a
``UsdGeomMesh`` at ``/<name>/face`` with the mesh's polygons (quads stay quads), its UVs as
the face-varying primvar ``st`` and ``points`` (and ``extent``) sampled at time codes
``0 .. F-1``; the stage's ``timeCodesPerSecond`` and ``framesPerSecond`` are the take's frame
rate, its start and end time codes the take's range, ``metersPerUnit`` and ``upAxis`` the
mesh's. ``.usdc`` is the binary crate format, ``.usda`` text. Points are in file order.

Streaming (:class:`UsdFrameWriter`, what ``facedrive animate`` uses)
    A USD layer holds its time samples in memory until it is saved, so a take larger than
    ``clip_bytes`` of points is written as USD *value clips*: the frames go to clip layers
    of about ``clip_bytes`` each, saved and let go as they fill, in a folder
    ``OUT.clips-XXXXXXXX`` beside the output; the output itself holds the topology, the UVs
    and the ``clips`` metadata (asset paths, active clip per time, identity times, a
    manifest). Any USD reader composes them into one animated mesh. Each clip also holds
    the next clip's first frame, so a renderer's sub-frame samples at a clip boundary
    interpolate as in one layer. A take that fits is one self-contained layer.
"""

from __future__ import annotations

import secrets
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError, one_of, positive_int, positive_number
from ..files import AtomicFile, temporary_folder
from ..mesh import Mesh, as_mesh
from ._frames import _checked_frames, _checked_suffix
from .stream import FrameWriter

__all__ = ["USD_SUFFIXES", "UsdReport", "UsdFrameWriter", "write_usd", "read_usd", "usd_available"]

#: Bytes of float32 points a USD layer may hold before the take is split into value clips.
CLIP_BYTES = 512 * 2**20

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
    mesh = as_mesh(mesh, name="mesh")
    frames = _checked_frames(mesh, frames)
    with UsdFrameWriter(path, mesh, len(frames), frame_rate, meters_per_unit=meters_per_unit, up_axis=up_axis,
                        name=name, progress=progress) as writer:
        writer.write(frames)
    return UsdReport(writer.path, len(frames), writer.path.stat().st_size, time.perf_counter() - started)


class UsdFrameWriter(FrameWriter):
    """Stream frames into a USD point cache: one layer, or value clips for a take larger than memory.

    Parameters
    ----------
    path : str or Path
        Output ending in ``.usdc`` or ``.usda``.
    mesh : Mesh
    n_frames : int
    frame_rate : float
    meters_per_unit, up_axis, name, progress
        As :func:`write_usd`.
    clip_bytes : int
        Points a layer holds before the take goes to value clips (see the module notes).

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export.usd import UsdFrameWriter, read_usd
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> with UsdFrameWriter("/tmp/tri.usdc", mesh, 6, 24.0, clip_bytes=72) as out:  # doctest: +SKIP
    ...     out.write(np.zeros((6, 3, 3)))
    >>> read_usd("/tmp/tri.usdc")[0].shape  # doctest: +SKIP
    (6, 3, 3)
    """

    def __init__(self, path, mesh: Mesh, n_frames: int, frame_rate: float, *, meters_per_unit: float = 0.01,
                 up_axis: str = "y", name: str = "facedrive", progress=None, clip_bytes: int = CLIP_BYTES):
        super().__init__(path, mesh, n_frames, frame_rate)
        _checked_suffix(self.path, USD_SUFFIXES, "USD point cache")
        scale = positive_number(meters_per_unit, "meters_per_unit")
        axis = one_of(up_axis, _UP_AXES, "up_axis")
        clip_bytes = positive_int(clip_bytes, "clip_bytes")
        self._pxr = _pxr()
        # the output's lock and temporary, held for the whole take: a second writer of this output is refused now
        self._output = AtomicFile(self.path)
        try:
            self._start(scale, axis, name, progress, clip_bytes)
        except BaseException:
            self.abort()
            raise

    def _start(self, scale, axis, name, progress, clip_bytes) -> None:
        _, Sdf, Usd, UsdGeom, Vt = self._pxr
        self._progress = progress
        root = "".join(c if c.isalnum() or c == "_" else "_" for c in str(name)) or "facedrive"
        root = "_" + root if root[0].isdigit() else root
        self._face_path = f"/{root}/face"
        self._clip_frames = max(2, clip_bytes // (12 * self.mesh.n_vertices))
        self._clipped = self.n_frames > self._clip_frames

        self._layer = Sdf.Layer.CreateAnonymous(self.path.suffix.lower())  # held here: it outlives the stage
        stage = self._stage = Usd.Stage.Open(self._layer)
        stage.SetTimeCodesPerSecond(self.frame_rate)
        stage.SetFramesPerSecond(self.frame_rate)
        stage.SetStartTimeCode(0)
        stage.SetEndTimeCode(self.n_frames - 1)
        UsdGeom.SetStageMetersPerUnit(stage, scale)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if axis == "y" else UsdGeom.Tokens.z)
        xform = UsdGeom.Xform.Define(stage, f"/{root}")
        stage.SetDefaultPrim(xform.GetPrim())
        face = UsdGeom.Mesh.Define(stage, self._face_path)
        face.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        valid = self.mesh.faces >= 0
        face.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(valid.sum(axis=1).astype(np.int32)))
        face.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(self.mesh.faces[valid].astype(np.int32)))
        if self.mesh.uv is not None and self.mesh.face_uv is not None:
            st = UsdGeom.PrimvarsAPI(face).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                         UsdGeom.Tokens.faceVarying)
            st.Set(Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(self.mesh.uv, dtype=np.float32)))
            st.SetIndices(Vt.IntArray.FromNumpy(self.mesh.face_uv[valid].astype(np.int32)))
        self._points, self._extent = face.CreatePointsAttr(), face.CreateExtentAttr()
        self._face = face
        if self._clipped:
            # a fresh folder name for every write: the old output and its clips stay whole until the new output
            # replaces it, and a killed write leaves only a staging folder the next write removes
            self._clips_name = f"{self.path.name}.clips-{secrets.token_hex(4)}"
            self._staging = temporary_folder(self._parent, self._clips_name)
            self._clip_starts: list[int] = []
            self._clip = None

    # ------------------------------------------------------------------ frames

    def _write(self, frames: np.ndarray) -> None:
        Vt = self._pxr[4]
        frames = np.ascontiguousarray(frames, dtype=np.float32)
        lows, highs = frames.min(axis=1), frames.max(axis=1)
        step = max(1, self.n_frames // 20)
        for i, frame in enumerate(frames):  # one time sample a frame: USD's own unit of work
            t = self.written + i
            points, extent = Vt.Vec3fArray.FromNumpy(frame), Vt.Vec3fArray.FromNumpy(np.stack([lows[i], highs[i]]))
            if not self._clipped:
                self._points.Set(points, t)
                self._extent.Set(extent, t)
            else:
                if self._clip is not None and t - self._clip_starts[-1] == self._clip_frames:
                    self._sample(t, points, extent)  # the next clip's first frame: boundaries interpolate
                    self._save_clip()
                if self._clip is None:
                    self._new_clip(t)
                self._sample(t, points, extent)
            if self._progress is not None and (t % step == 0 or t == self.n_frames - 1):
                self._progress("USD: time samples", t + 1, self.n_frames)

    def _new_clip(self, start: int) -> None:
        _, Sdf, _, _, _ = self._pxr
        layer = Sdf.Layer.CreateAnonymous(".usdc")
        prim = Sdf.CreatePrimInLayer(layer, self._face_path)
        prim.specifier = Sdf.SpecifierOver
        self._clip = (layer, Sdf.AttributeSpec(prim, "points", Sdf.ValueTypeNames.Point3fArray).path,
                      Sdf.AttributeSpec(prim, "extent", Sdf.ValueTypeNames.Float3Array).path)
        self._clip_starts.append(start)

    def _sample(self, t: int, points, extent) -> None:
        layer, points_path, extent_path = self._clip
        layer.SetTimeSample(points_path, t, points)
        layer.SetTimeSample(extent_path, t, extent)

    def _clip_name(self, index: int) -> str:
        return f"clip_{index:05d}.usdc"

    def _save_clip(self) -> None:
        layer = self._clip[0]
        if not layer.Export(str(self._staging / self._clip_name(len(self._clip_starts) - 1))):
            raise FaceDriveError(f"{self.path}: could not write a USD clip layer in {self._staging}")
        self._clip = None  # the layer and its samples are let go

    # ------------------------------------------------------------------ finish

    def _close(self) -> None:
        try:
            if self._clipped:
                self._save_clip()
                self._write_clip_metadata()
                final = self._parent / self._clips_name
                self._staging.replace(final)
                self._staging = final  # removed by abort if the main layer fails
            self._export_main_layer(self._output.tmp)
            self._output.commit()
        except BaseException:
            self.abort()
            raise
        # the new output is in place: an earlier write's clips, and a killed write's staging, are now unreferenced
        for pattern in (f"{self.path.name}.clips-*", f".{self.path.name}.clips-*.partial.*",
                        f".{self.path.name}.clips-*.facedrive-staging.*"):
            for old in self._parent.glob(pattern):
                if old.name != getattr(self, "_clips_name", None) and old.is_dir():
                    shutil.rmtree(old, ignore_errors=True)

    def _write_clip_metadata(self) -> None:
        _, Sdf, _, _, Vt = self._pxr
        folder = f"./{self._clips_name}"
        manifest = Sdf.Layer.CreateAnonymous(".usda")
        prim = Sdf.CreatePrimInLayer(manifest, self._face_path)
        prim.specifier = Sdf.SpecifierOver
        Sdf.AttributeSpec(prim, "points", Sdf.ValueTypeNames.Point3fArray)
        Sdf.AttributeSpec(prim, "extent", Sdf.ValueTypeNames.Float3Array)
        if not manifest.Export(str(self._staging / "manifest.usda")):
            raise FaceDriveError(f"{self.path}: could not write the USD clip manifest in {self._staging}")
        # authored on the layer with the stage let go: a stage would try to open the clips relative to an anonymous
        # layer (and warn) before the files are where the output's relative paths point
        self._stage = self._face = None
        self._layer.GetPrimAtPath(Sdf.Path(self._face_path)).SetInfo("clips", {"default": {
            "assetPaths": Sdf.AssetPathArray([f"{folder}/{self._clip_name(i)}" for i in range(len(self._clip_starts))]),
            "primPath": self._face_path,
            "active": Vt.Vec2dArray([(float(s), float(i)) for i, s in enumerate(self._clip_starts)]),
            "times": Vt.Vec2dArray([(0.0, 0.0), (float(self.n_frames - 1), float(self.n_frames - 1))]),
            "manifestAssetPath": Sdf.AssetPath(f"{folder}/manifest.usda"),
        }})

    def _export_main_layer(self, tmp: Path) -> None:
        layer_path = tmp.with_name(tmp.name + self.path.suffix)  # USD picks the format from the suffix
        try:
            if not self._layer.Export(str(layer_path)):  # a full disk, too: usd-core reports it as False
                raise FaceDriveError(f"{self.path}: usd-core could not write the layer (is the disk full?)")
            layer_path.replace(tmp)
        finally:
            layer_path.unlink(missing_ok=True)

    def abort(self) -> None:
        staging = getattr(self, "_staging", None)
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
        self._clip = None
        output = getattr(self, "_output", None)
        if output is not None:
            output.discard()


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
