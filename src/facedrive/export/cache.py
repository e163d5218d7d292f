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

from ..errors import FaceDriveError
from ..limits import load_json, load_npz

__all__ = ["read_point_cache", "SEQUENCE_SUFFIXES", "RAW_HEADER_BYTES"]

#: Bytes of the JSON header of a ``.raw`` point cache (:class:`~facedrive.export.stream.RawFrameWriter`).
RAW_HEADER_BYTES = 4096
RAW_FORMAT = "facedrive-raw-point-cache"

#: Per-frame file formats that :func:`write_obj_sequence` writes.
SEQUENCE_SUFFIXES = (".obj", ".ply")

_FRAME_NAME = re.compile(r"frame_\d{5,}\.(obj|ply)")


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
