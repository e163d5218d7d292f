"""Per-vertex animation files: OBJ/PLY sequences (one file per frame) and the NPZ point cache.

These keep every frame exactly (float32 for the NPZ cache, shortest round-trip numbers for OBJ); the
compact morph-target GLB (:mod:`facedrive.export.gltf`) and the USD point cache
(:mod:`facedrive.export.usd`) are measured against them.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError, positive_number
from ..files import atomic_folder, atomic_write
from ..limits import load_json, load_npz
from ..mesh import Mesh, as_mesh, obj_face_block, obj_uv_block, obj_vertex_block, save_mesh
from ._frames import _checked_frames, _checked_suffix

__all__ = ["write_obj_sequence", "write_point_cache", "read_point_cache", "SEQUENCE_SUFFIXES", "RAW_HEADER_BYTES"]

#: Bytes of the JSON header of a ``.raw`` point cache (:class:`~facedrive.export.stream.RawFrameWriter`).
RAW_HEADER_BYTES = 4096
RAW_FORMAT = "facedrive-raw-point-cache"

#: Per-frame file formats that :func:`write_obj_sequence` writes.
SEQUENCE_SUFFIXES = (".obj", ".ply")

_FRAME_NAME = re.compile(r"frame_\d{5,}\.(obj|ply)")


def write_obj_sequence(folder, mesh: Mesh, frames, suffix: str = ".obj") -> list[Path]:
    """Write one mesh file per frame: ``folder/frame_00000.obj``, ``frame_00001.obj``, ...

    The files are written into a temporary sibling folder that is renamed into place at the
    end, so a failure leaves no partial sequence. An existing ``folder`` is replaced only if
    it is empty or holds nothing but frame files (a previous sequence); anything else is
    refused rather than deleted.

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
    >>> from facedrive.export import write_obj_sequence
    >>> files = write_obj_sequence("/tmp/seq", mesh, frames)  # doctest: +SKIP
    >>> files[0].name  # doctest: +SKIP
    'frame_00000.obj'
    """
    folder = Path(folder)
    suffix = suffix.lower() if isinstance(suffix, str) else suffix
    if suffix not in SEQUENCE_SUFFIXES:
        raise FaceDriveError(f"suffix: expected one of {', '.join(SEQUENCE_SUFFIXES)}, got {suffix!r}")
    mesh = as_mesh(mesh, name="mesh")
    frames = _checked_frames(mesh, frames)
    parent = folder.parent if str(folder.parent) else Path(".")
    if not parent.is_dir():
        raise FaceDriveError(f"{folder}: parent folder {parent} does not exist")
    if folder.exists():
        if not folder.is_dir():
            raise FaceDriveError(f"{folder}: exists and is not a folder")
        strangers = [p.name for p in folder.iterdir() if not (p.is_file() and _FRAME_NAME.fullmatch(p.name))]
        if strangers:
            raise FaceDriveError(
                f"{folder}: exists and holds files other than frame files (e.g. {strangers[0]}); "
                "choose an empty or new folder"
            )
    width = max(5, len(str(len(frames) - 1)))
    names = [f"frame_{i:0{width}d}{suffix}" for i in range(len(frames))]
    with atomic_folder(folder) as staging:  # crash-safe replace, one writer at a time
        if suffix == ".obj":
            # the polygons (and UVs) are the same in every frame: format them once
            shared = ""
            if mesh.uv is not None and mesh.face_uv is not None:
                shared = obj_uv_block(mesh.uv)
            shared += obj_face_block(mesh.faces, mesh.face_uv if mesh.uv is not None else None)
            for name, vertices in zip(names, frames, strict=True):
                (staging / name).write_text(
                    f"# written by facedrive: {name}\n" + obj_vertex_block(vertices) + shared
                )
        else:
            for name, vertices in zip(names, frames, strict=True):
                save_mesh(staging / name, mesh, vertices)
    return [folder / name for name in names]


def write_point_cache(path, mesh: Mesh, frames, frame_rate: float) -> Path:
    """Write an animation as an NPZ point cache.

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
    >>> import numpy as np
    >>> from facedrive.export import write_point_cache
    >>> write_point_cache("/tmp/anim.npz", mesh, frames, 30.0)  # doctest: +SKIP
    >>> np.load("/tmp/anim.npz")["vertices"].shape  # doctest: +SKIP
    (120, 11248, 3)
    """
    path = Path(path)
    _checked_suffix(path, (".npz",), "point cache")
    mesh = as_mesh(mesh, name="mesh")
    frames = _checked_frames(mesh, frames)
    rate = positive_number(frame_rate, "frame_rate")

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:  # a handle: numpy would append .npz to a bare name
            np.savez(handle, vertices=frames.astype(np.float32), faces=mesh.faces, frame_rate=np.float64(rate))

    atomic_write(path, write)
    return path


def read_point_cache(path, *, mmap: bool = True):
    """Read a point cache: an NPZ from :func:`write_point_cache`, or a ``.raw`` cache.

    Parameters
    ----------
    path : str or Path
        ``.npz``, or ``.raw`` (:class:`~facedrive.export.stream.RawFrameWriter`).
    mmap : bool
        Map a ``.raw`` cache's frames read-only instead of reading them (a take larger
        than memory can then be read frame by frame).

    Returns
    -------
    frames : (F, N, 3) float32 (a read-only ``numpy.memmap`` for a mapped ``.raw``)
    faces : (F', K) int64
    frame_rate : float

    Raises
    ------
    FaceDriveError
        If the file is missing, is not a point cache, or is shorter than its header says.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export import read_point_cache, write_point_cache
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> _ = write_point_cache("/tmp/tri.npz", mesh, np.stack([mesh.vertices] * 4), 30.0)
    >>> frames, faces, rate = read_point_cache("/tmp/tri.npz")
    >>> frames.shape, rate
    ((4, 3, 3), 30.0)
    """
    path = Path(path)
    if not path.is_file():
        raise FaceDriveError(f"{path}: no such file")
    if path.suffix.lower() == ".raw":
        return _read_raw_cache(path, mmap)
    data = load_npz(path)
    try:
        return data["vertices"], data["faces"], float(data["frame_rate"])
    except (KeyError, ValueError, TypeError) as exc:
        raise FaceDriveError(f"{path}: not a facedrive NPZ point cache ({exc})") from None


def _read_raw_cache(path: Path, mmap: bool):
    with open(path, "rb") as handle:
        head = handle.read(RAW_HEADER_BYTES)
    header = load_json(path, text=head)
    try:
        if not isinstance(header, dict) or header.get("format") != RAW_FORMAT or header.get("version") != 1:
            raise ValueError("not this format or version")
        blocks = {}
        for name in ("vertices", "faces"):
            block = header[name]
            shape = tuple(int(d) for d in block["shape"])
            dtype = np.dtype(block["dtype"])
            if dtype not in (np.dtype("<f4"), np.dtype("<i8")) or min(shape, default=0) < 0:
                raise ValueError(f"unexpected {name} layout")
            blocks[name] = (int(block["offset"]), dtype, shape)
        rate = float(header["frame_rate"])
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise FaceDriveError(f"{path}: not a facedrive raw point cache ({exc})") from None
    size = path.stat().st_size
    for name, (offset, dtype, shape) in blocks.items():
        if offset < RAW_HEADER_BYTES or offset + dtype.itemsize * math.prod(shape) > size:
            raise FaceDriveError(f"{path}: truncated raw point cache ({name} ends past the file's {size} bytes)")
    offset, dtype, shape = blocks["faces"]
    faces = np.fromfile(path, dtype=dtype, count=int(np.prod(shape)), offset=offset).reshape(shape).astype(np.int64)
    offset, dtype, shape = blocks["vertices"]
    if mmap and np.prod(shape) > 0:
        frames = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape)
    else:
        frames = np.fromfile(path, dtype=dtype, count=int(np.prod(shape)), offset=offset).reshape(shape)
    return frames, faces, rate
