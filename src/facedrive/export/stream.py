"""Writing a take as its frames come: the streaming side of ``facedrive animate``.

A take of a film-resolution head does not fit in memory (3,000 frames of a 714k-vertex
head are 26 GB of float32), so ``animate`` drives it in chunks and hands each chunk to a
*frame writer*, which writes it and forgets it. Every writer has the same small interface::

    writer = open_frame_writer(path, mesh, n_frames, frame_rate)   # facedrive.export.registry, or a class
    writer.write(chunk)        # (f, N, 3) frames, in order, as many calls as needed
    writer.close()             # complete: the file or folder appears under its name
    writer.abort()             # on failure: the partial output is removed

Writers are context managers (``close`` on success, ``abort`` on an exception). Output
is written to a temporary sibling and renamed into place by ``close``, so an interrupted
take leaves no half-written file and never clobbers an old one.

``.npz``
    The same archive as :func:`~facedrive.export.write_point_cache` (``vertices`` (F, N, 3)
    float32, ``faces``, ``frame_rate``), written as an uncompressed zip whose ``vertices``
    member is streamed: the .npy header is written first (F is known), then the chunks.
    ``numpy.load`` reads it as usual.
``.raw``
    A raw point cache: a JSON header padded to ``RAW_HEADER_BYTES``, then the frames as
    little-endian float32 (F, N, 3), then the polygons. Any language reads it with the
    offsets in the header; numpy maps it without reading (:func:`~facedrive.export.read_point_cache`,
    or ``numpy.memmap(path, "<f4", "r", offset=4096, shape=(F, N, 3))``).
folder
    One OBJ or PLY file per frame, as :func:`~facedrive.export.write_obj_sequence`.

``.usdc`` / ``.usda``
    :class:`~facedrive.export.usd.UsdFrameWriter`: time samples appended as the frames
    come, in value clips once the take outgrows one layer's memory.

Another format joins by subclassing :class:`FrameWriter`.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError, one_of, positive_int, positive_number
from ..files import AtomicFile, atomic_folder
from ..mesh import Mesh, as_mesh, obj_face_block, obj_uv_block, obj_vertex_block, save_mesh
from ._frames import _checked_frames, _checked_suffix
from .cache import _FRAME_NAME, RAW_FORMAT, RAW_HEADER_BYTES, SEQUENCE_SUFFIXES

__all__ = ["FrameWriter", "NpzFrameWriter", "RawFrameWriter", "FrameFolderWriter", "write_point_cache",
           "write_obj_sequence"]

_RAW_ALIGN = 64  # the polygons start on a cache-line boundary after the frames


class FrameWriter:
    """Base of the frame writers: ``write(chunk)`` in frame order, then ``close()``.

    Parameters
    ----------
    path : str or Path
        The output; its folder must exist.
    mesh : Mesh
        Supplies the polygons (and the vertex count every chunk must have).
    n_frames : int
        Frames the take will have; ``close`` refuses an output that received fewer or more.
    frame_rate : float
        Frames per second.
    """

    def __init__(self, path, mesh: Mesh, n_frames: int, frame_rate: float):
        self.path = Path(path)
        self.mesh = as_mesh(mesh, name="mesh")
        self.n_frames = positive_int(n_frames, "n_frames")
        self.frame_rate = positive_number(frame_rate, "frame_rate")
        self.written = 0
        parent = self.path.parent if str(self.path.parent) else Path(".")
        if not parent.is_dir():
            raise FaceDriveError(f"{self.path}: output folder {parent} does not exist")
        self._parent = parent

    def write(self, frames) -> None:
        """Append frames of shape (f, N, 3) (or one frame (N, 3))."""
        x = np.asarray(frames)
        if x.ndim == 2:
            x = x[None]
        n = self.mesh.n_vertices
        if x.ndim != 3 or x.shape[1:] != (n, 3):
            raise FaceDriveError(f"{self.path}: expected frames of shape (f, {n}, 3), got {x.shape}")
        if self.written + len(x) > self.n_frames:
            raise FaceDriveError(f"{self.path}: more frames than the {self.n_frames} announced")
        try:
            self._write(x)
        except OSError as exc:  # a full disk, a quota, a file too large: name the output, leave nothing
            self.abort()
            raise self._cannot_write(exc) from None
        self.written += len(x)

    def close(self) -> None:
        """Finish the output and rename it into place."""
        if self.written != self.n_frames:
            self.abort()
            raise FaceDriveError(f"{self.path}: {self.written} of {self.n_frames} frames written; output discarded")
        try:
            self._close()
        except OSError as exc:
            self.abort()
            raise self._cannot_write(exc) from None

    def _cannot_write(self, exc: OSError) -> FaceDriveError:
        return FaceDriveError(f"{self.path}: cannot write ({exc.strerror or exc}); nothing was left behind")

    def abort(self) -> None:
        """Remove the partial output; the old file or folder, if any, is left as it was."""

    def _write(self, frames: np.ndarray) -> None:  # pragma: no cover - every writer overrides it
        raise NotImplementedError

    def _close(self) -> None:  # pragma: no cover - every writer overrides it
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()


class _TemporaryFileWriter(FrameWriter):
    """A writer into one temporary sibling file, renamed over the output by ``close``.

    The output's lock is held from the first frame to the rename (:class:`~facedrive.files.AtomicFile`), so a
    second writer of the same output is refused while this one streams.
    """

    def _open_temporary(self, suffix: str):
        self._output = AtomicFile(self.path, suffix=suffix)
        return self._output.open()

    def _publish(self) -> None:
        self._output.commit()  # the replaced file's mode is kept

    def abort(self) -> None:
        output = getattr(self, "_output", None)
        if output is not None:
            output.discard()


class NpzFrameWriter(_TemporaryFileWriter):
    """Stream frames into an NPZ point cache (the layout of :func:`write_point_cache`).

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from facedrive import Mesh
    >>> tri = Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "take.npz"
    >>> with NpzFrameWriter(path, tri, n_frames=4, frame_rate=30.0) as out:
    ...     out.write(np.zeros((3, 3, 3)))
    ...     out.write(np.ones((1, 3, 3)))
    >>> np.load(path)["vertices"][:, 0, 0].tolist()
    [0.0, 0.0, 0.0, 1.0]
    """

    def __init__(self, path, mesh: Mesh, n_frames: int, frame_rate: float):
        super().__init__(path, mesh, n_frames, frame_rate)
        if self.path.suffix.lower() != ".npz":
            raise FaceDriveError(f"{self.path}: a point cache must end in .npz")
        self._file = self._open_temporary(".npz")
        self._zip = None
        try:
            # stored, not deflated: float noise hardly compresses and deflate would cost more than driving
            self._zip = zipfile.ZipFile(self._file, "w", compression=zipfile.ZIP_STORED, allowZip64=True)
            self._member = self._zip.open("vertices.npy", "w", force_zip64=True)
            header = {"descr": np.lib.format.dtype_to_descr(np.dtype(np.float32)), "fortran_order": False,
                      "shape": (self.n_frames, self.mesh.n_vertices, 3)}
            np.lib.format.write_array_header_1_0(self._member, header)
        except BaseException:
            self.abort()
            raise

    def _write(self, frames: np.ndarray) -> None:
        self._member.write(np.ascontiguousarray(frames, dtype=np.float32).tobytes())

    def _close(self) -> None:
        try:
            self._member.close()
            for name, array in (("faces", self.mesh.faces), ("frame_rate", np.float64(self.frame_rate))):
                with self._zip.open(f"{name}.npy", "w") as member:
                    np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)
            self._zip.close()
            self._publish()
        except BaseException:
            self.abort()
            raise

    def abort(self) -> None:
        try:
            member = getattr(self, "_member", None)
            if member is not None and not member.closed:
                member.close()
            if self._zip is not None:
                self._zip.close()
        except (OSError, ValueError):
            pass  # already closed or broken: the temporary file goes anyway
        super().abort()


class RawFrameWriter(_TemporaryFileWriter):
    """Stream frames into a raw float32 point cache with a JSON header (memory-mappable).

    Layout: ``RAW_HEADER_BYTES`` of UTF-8 JSON padded with spaces and ending in a newline,
    which gives ``format``, ``version``, ``frame_rate`` and, for ``vertices`` and ``faces``,
    the byte ``offset``, numpy ``dtype`` and ``shape``; the frames (F, N, 3) as ``<f4``
    right after it; then the polygons (F', K) as ``<i8``, padded with -1 like
    :class:`~facedrive.Mesh`.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from facedrive import Mesh
    >>> from facedrive.export import read_point_cache
    >>> tri = Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "take.raw"
    >>> with RawFrameWriter(path, tri, n_frames=3, frame_rate=60.0) as out:
    ...     out.write(np.zeros((2, 3, 3)))
    ...     out.write(np.ones((3, 3)))
    >>> frames, faces, rate = read_point_cache(path)
    >>> frames[:, 0, 0].tolist(), faces.tolist(), rate
    ([0.0, 0.0, 1.0], [[0, 1, 2]], 60.0)
    >>> np.memmap(path, "<f4", "r", offset=4096, shape=(3, 3, 3))[2, 0, 0]
    np.float32(1.0)
    """

    def __init__(self, path, mesh: Mesh, n_frames: int, frame_rate: float):
        import json

        super().__init__(path, mesh, n_frames, frame_rate)
        if self.path.suffix.lower() != ".raw":
            raise FaceDriveError(f"{self.path}: a raw point cache must end in .raw")
        frame_bytes = self.n_frames * self.mesh.n_vertices * 3 * 4
        faces_offset = -(-(RAW_HEADER_BYTES + frame_bytes) // _RAW_ALIGN) * _RAW_ALIGN
        self._padding = faces_offset - RAW_HEADER_BYTES - frame_bytes
        header = json.dumps({
            "format": RAW_FORMAT, "version": 1, "frame_rate": self.frame_rate,
            "vertices": {"offset": RAW_HEADER_BYTES, "dtype": "<f4", "shape": [self.n_frames, self.mesh.n_vertices, 3]},
            "faces": {"offset": faces_offset, "dtype": "<i8", "shape": list(self.mesh.faces.shape)},
        }).encode()
        self._file = self._open_temporary(".raw")
        try:
            self._file.write(header.ljust(RAW_HEADER_BYTES - 1) + b"\n")
        except BaseException:
            self.abort()
            raise

    def _write(self, frames: np.ndarray) -> None:
        self._file.write(np.ascontiguousarray(frames, dtype="<f4").tobytes())

    def _close(self) -> None:
        try:
            self._file.write(b"\0" * self._padding)
            self._file.write(np.ascontiguousarray(self.mesh.faces, dtype="<i8").tobytes())
            self._publish()
        except BaseException:
            self.abort()
            raise



class FrameFolderWriter(FrameWriter):
    """Stream frames into a folder of per-frame files (the layout of :func:`write_obj_sequence`).

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from facedrive import Mesh
    >>> tri = Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> folder = pathlib.Path(tempfile.mkdtemp()) / "frames"
    >>> with FrameFolderWriter(folder, tri, n_frames=2, frame_rate=24.0) as out:
    ...     out.write(np.zeros((2, 3, 3)))
    >>> sorted(p.name for p in folder.iterdir())
    ['frame_00000.obj', 'frame_00001.obj']
    """

    def __init__(self, path, mesh: Mesh, n_frames: int, frame_rate: float, suffix: str = ".obj"):
        super().__init__(path, mesh, n_frames, frame_rate)
        self.suffix = suffix.lower() if isinstance(suffix, str) else suffix
        one_of(self.suffix, SEQUENCE_SUFFIXES, "suffix")
        if self.path.exists():
            if not self.path.is_dir():
                raise FaceDriveError(f"{self.path}: exists and is not a folder")
            # an early, friendly refusal; atomic_folder checks again under the lock. By name: a frame file that
            # another writer's swap moves away meanwhile is no stranger
            try:
                entries = list(self.path.iterdir())
            except FileNotFoundError:  # swapped away by another writer: nothing of ours to keep
                entries = []
            strangers = [p.name for p in entries if not _FRAME_NAME.fullmatch(p.name) or p.is_dir()]
            if strangers:
                raise FaceDriveError(f"{self.path}: exists and holds files other than frame files (e.g. "
                                     f"{strangers[0]}); choose an empty or new folder")
        self._width = max(5, len(str(self.n_frames - 1)))
        self._shared = ""
        if self.suffix == ".obj":  # polygons and UVs are the same in every frame: format them once
            m = self.mesh
            if m.uv is not None and m.face_uv is not None:
                self._shared = obj_uv_block(m.uv)
            self._shared += obj_face_block(m.faces, m.face_uv if m.uv is not None else None)
        # the crash-safe folder swap of write_obj_sequence, held open while the frames come
        self._folder = atomic_folder(self.path, replaceable=_FRAME_NAME.fullmatch)
        self._staging = self._folder.__enter__()

    def _write(self, frames: np.ndarray) -> None:
        frames = np.asarray(frames, dtype=np.float64)  # numbers formatted as write_obj_sequence formats them
        for i, vertices in enumerate(frames, start=self.written):  # one file per frame, by definition
            name = f"frame_{i:0{self._width}d}{self.suffix}"
            if self.suffix == ".obj":
                (self._staging / name).write_text(f"# written by facedrive: {name}\n" + obj_vertex_block(vertices)
                                                  + self._shared)
            else:
                save_mesh(self._staging / name, self.mesh, np.asarray(vertices, dtype=np.float64))

    def _close(self) -> None:
        folder, self._folder = self._folder, None
        if folder is not None:
            folder.__exit__(None, None, None)  # the swap: staging becomes the folder

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.close()
            return
        folder, self._folder = self._folder, None
        if folder is not None:  # the staging folder goes; a failed write is named as atomic_folder names it
            folder.__exit__(kind, value, traceback)

    def abort(self) -> None:
        folder, self._folder = self._folder, None
        if folder is not None:
            reason = RuntimeError("stream aborted")
            folder.__exit__(RuntimeError, reason, None)  # staging deleted, the old folder left as it was


# ----------------------------------------------------------------------------- a whole take at once


def write_obj_sequence(folder, mesh: Mesh, frames, suffix: str = ".obj") -> list[Path]:
    """Write one mesh file per frame: ``folder/frame_00000.obj``, ``frame_00001.obj``, ...

    The :class:`FrameFolderWriter` fed once: the files are written into a temporary sibling
    folder renamed into place at the end, so a failure leaves no partial sequence. An
    existing ``folder`` is replaced only if it is empty or holds nothing but frame files (a
    previous sequence); anything else is refused rather than deleted.

    Parameters
    ----------
    folder : str or Path
        Output folder; its parent must exist.
    mesh : Mesh
        Supplies polygons (quads stay quads) and, for OBJ, texture coordinates.
    frames : (F, N, 3) array
        Vertex positions of each frame.
    suffix : {".obj", ".ply"}
        File format. OBJ keeps UVs; its face block is formatted once and shared by all
        frames. PLY is written through :func:`facedrive.mesh.save_mesh`.

    Returns
    -------
    list of Path
        The frame files, in frame order.

    Raises
    ------
    FaceDriveError
        On an unknown suffix, frames of the wrong shape, a missing parent folder or an
        existing folder that holds other files.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from facedrive import Mesh
    >>> tri = Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> files = write_obj_sequence(pathlib.Path(tempfile.mkdtemp()) / "seq", tri, np.zeros((2, 3, 3)))
    >>> [f.name for f in files]
    ['frame_00000.obj', 'frame_00001.obj']
    """
    suffix = suffix.lower() if isinstance(suffix, str) else suffix
    one_of(suffix, SEQUENCE_SUFFIXES, "suffix")
    mesh = as_mesh(mesh, name="mesh")
    frames = _checked_frames(mesh, frames)
    with FrameFolderWriter(folder, mesh, len(frames), 1.0, suffix=suffix) as writer:
        writer.write(frames)
    width = writer._width
    return [writer.path / f"frame_{i:0{width}d}{suffix}" for i in range(len(frames))]


def write_point_cache(path, mesh: Mesh, frames, frame_rate: float) -> Path:
    """Write an animation as an NPZ point cache: the :class:`NpzFrameWriter` fed once.

    The archive holds ``vertices`` (F, N, 3) float32, ``faces`` (F', K) int64 (padded with
    -1 like :class:`~facedrive.Mesh`) and ``frame_rate`` (a float64 scalar); read it with
    ``numpy.load``.

    Parameters
    ----------
    path : str or Path
        Output file ending in ``.npz``; written atomically.
    mesh : Mesh
        Supplies the polygons.
    frames : (F, N, 3) array
        Vertex positions of each frame.
    frame_rate : float
        Frames per second.

    Returns
    -------
    Path

    Raises
    ------
    FaceDriveError
        On a wrong suffix, frames of the wrong shape or a non-positive frame rate.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from facedrive import Mesh
    >>> tri = Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> path = write_point_cache(pathlib.Path(tempfile.mkdtemp()) / "anim.npz", tri, np.zeros((4, 3, 3)), 30.0)
    >>> np.load(path)["vertices"].shape
    (4, 3, 3)
    """
    path = Path(path)
    _checked_suffix(path, (".npz",), "point cache")
    mesh = as_mesh(mesh, name="mesh")
    frames = _checked_frames(mesh, frames)
    with NpzFrameWriter(path, mesh, len(frames), frame_rate) as writer:
        writer.write(frames)
    return path
