"""Animation export: glTF 2.0 binary with morph-target animation, OBJ/PLY sequences, point caches.

A driven animation is a sequence of frames ``X_f`` (F, N, 3) on one mesh. glTF has no
per-frame vertex streams, but it has morph targets: a frame is ``base + sum_k w_fk T_k``.
:func:`write_glb` finds a small set of targets by a truncated SVD of the displacements
``D_f = X_f - base`` (an affine rank-K fit ``D ≈ 1 mu^T + W V^T``, the Eckart-Young optimum
for the mean-centred data), with K the smallest count whose largest per-vertex error over
all frames is within ``tolerance``.

The weights are mapped affinely into [0, 1] and the constant part becomes one extra target,
``"offset"``, held at weight 1: every weight then lies in the default shape-key slider range.
This matters for Blender, whose importer widens a shape key's slider range from the first
key frame only, and whose shape-key values are clamped to that range, so negative SVD
weights would otherwise be cut off. The base positions stay the neutral mesh, so with all
weights at 0 a viewer shows the undriven face.
"""

from __future__ import annotations

import json
import re
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..errors import FaceDriveError, positive_number
from ..files import atomic_folder, atomic_write
from ..mesh import Mesh, as_mesh, obj_face_block, obj_uv_block, obj_vertex_block, save_mesh

__all__ = [
    "GlbReport",
    "GlbAnimation",
    "write_glb",
    "read_glb",
    "write_obj_sequence",
    "write_point_cache",
    "SEQUENCE_SUFFIXES",
]

#: Per-frame file formats that :func:`write_obj_sequence` writes.
SEQUENCE_SUFFIXES = (".obj", ".ply")

_FLOAT, _UINT16, _UINT32 = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TRIANGLES = 4
_GLB_MAGIC, _GLB_VERSION = 0x46546C67, 2
_CHUNK_JSON, _CHUNK_BIN = 0x4E4F534A, 0x004E4942
_OFFSET_TARGET = "offset"


@dataclass(frozen=True)
class GlbReport:
    """What :func:`write_glb` wrote.

    Attributes
    ----------
    path : Path
    n_frames : int
    n_targets : int
        Morph targets in the file, the ``"offset"`` target included.
    max_error : float
        Largest per-vertex distance, over all frames, between an input frame and the frame
        the file reconstructs (``base + sum_k w_fk T_k`` from the stored float32 data), in
        mesh units.
    rms_error : float
        Root mean square of the same per-vertex distances.
    tolerance : float
    file_bytes : int
    """

    path: Path
    n_frames: int
    n_targets: int
    max_error: float
    rms_error: float
    tolerance: float
    file_bytes: int

    @property
    def tolerance_met(self) -> bool:
        return self.max_error <= self.tolerance


@dataclass(frozen=True)
class GlbAnimation:
    """A morph-target animation read back from a GLB file by :func:`read_glb`.

    Attributes
    ----------
    positions : (N, 3) float64
        Base vertex positions.
    triangles : (T, 3) int64
    targets : (K, N, 3) float64
        Morph target POSITION displacements.
    target_names : tuple of str
    times : (F,) float64
        Key frame times in seconds.
    weights : (F, K) float64
        Morph weights at the key frames.
    """

    positions: np.ndarray
    triangles: np.ndarray
    targets: np.ndarray
    target_names: tuple[str, ...]
    times: np.ndarray
    weights: np.ndarray

    @property
    def frames(self) -> np.ndarray:
        """Vertex positions at the key frames, (F, N, 3): ``base + sum_k w_fk T_k``."""
        return self.positions[None] + np.tensordot(self.weights, self.targets, axes=1)


# ----------------------------------------------------------------------------- validation


def _checked_frames(mesh: Mesh, frames, name: str = "frames") -> np.ndarray:
    try:
        frames = np.asarray(frames, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FaceDriveError(f"{name}: not a numeric array ({exc})") from None
    if frames.ndim == 2:
        frames = frames[None]
    n = mesh.n_vertices
    if frames.ndim != 3 or frames.shape[1:] != (n, 3):
        raise FaceDriveError(f"{name}: expected shape (F, {n}, 3) for the {n}-vertex mesh, got {frames.shape}")
    if frames.shape[0] == 0:
        raise FaceDriveError(f"{name}: the animation has no frames")
    bad = ~np.isfinite(frames).all(axis=(1, 2))
    if bad.any():
        raise FaceDriveError(
            f"{name}: {int(bad.sum())} frames hold NaN or infinite coordinates (first: frame {int(np.flatnonzero(bad)[0])})"
        )
    return frames


def _checked_suffix(path: Path, allowed: tuple[str, ...], what: str) -> None:
    if path.suffix.lower() not in allowed:
        raise FaceDriveError(f"{path}: a {what} must end in {' or '.join(allowed)}")


# ----------------------------------------------------------------------------- compression


def _compress(displacements: np.ndarray, tolerance: float, max_modes: int):
    """Affine truncated SVD of (F, N, 3) displacements.

    Returns ``offset (N, 3)``, ``weights (F, K)`` in [0, 1] and ``modes (K, N, 3)`` with
    ``displacements ≈ offset + weights @ modes``; K is the smallest count (at most
    ``max_modes``) whose largest per-vertex error is within ``tolerance``.
    """
    f, n, _ = displacements.shape
    # coordinate-major columns (all x, then all y, then all z) keep the error sums contiguous
    flat = displacements.transpose(0, 2, 1).reshape(f, 3 * n)
    mean = flat.mean(axis=0)
    centred = flat - mean
    # the SVD through the F x F Gram matrix: F is far below 3N, and only the first modes are
    # needed; eigenvalues below 1e-12 of the largest are rounding noise and count as zero
    eigenvalues, eigenvectors = np.linalg.eigh(centred @ centred.T)
    eigenvalues, eigenvectors = eigenvalues[::-1], eigenvectors[:, ::-1]
    rank = int(np.sum(eigenvalues > eigenvalues[0] * 1e-12)) if eigenvalues[0] > 0 else 0
    residual = centred.copy()
    scores, modes = [], []
    while len(modes) < min(max_modes, rank) and _max_vertex_error(residual, n) > tolerance:
        k = len(modes)
        singular = np.sqrt(eigenvalues[k])
        mode = (eigenvectors[:, k] @ centred) / singular
        score = eigenvectors[:, k] * singular
        residual -= np.outer(score, mode)
        scores.append(score)
        modes.append(mode)
    scores = np.array(scores).reshape(len(modes), f).T
    modes = np.array(modes).reshape(len(modes), 3 * n)
    low, high = scores.min(axis=0), scores.max(axis=0)
    span = np.where(high > low, high - low, 1.0)
    weights = (scores - low) / span
    offset = mean + low @ modes
    modes = (modes * span[:, None]).reshape(len(modes), 3, n).transpose(0, 2, 1)
    return offset.reshape(3, n).T, weights, modes


def _max_vertex_error(residual: np.ndarray, n: int) -> float:
    squared = residual * residual
    return float(np.sqrt((squared[:, :n] + squared[:, n : 2 * n] + squared[:, 2 * n :]).max()))


def _vertex_normals(shapes: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals of (S, N, 3) shapes; (0, 0, 1) where undefined."""
    s, n, _ = shapes.shape
    a, b, c = (shapes[:, triangles[:, i]] for i in range(3))
    face_normals = np.cross(b - a, c - a)  # (S, T, 3), length = twice the area
    t = len(triangles)
    incidence = sp.csr_matrix(
        (np.ones(3 * t), (triangles.ravel(), np.repeat(np.arange(t), 3))), shape=(n, t)
    )
    summed = (incidence @ face_normals.transpose(1, 0, 2).reshape(t, 3 * s)).reshape(n, s, 3)
    summed = summed.transpose(1, 0, 2)
    length = np.linalg.norm(summed, axis=2, keepdims=True)
    fallback = np.broadcast_to(np.array([0.0, 0.0, 1.0]), summed.shape)
    return np.where(length > 1e-12, summed / np.where(length > 1e-12, length, 1.0), fallback)


# ----------------------------------------------------------------------------- GLB writing


class _BinaryBuilder:
    """Accumulates accessors, buffer views and the binary chunk of a glTF file."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.size = 0
        self.buffer_views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, kind: str, component: int, *, target=None, bounds=False) -> int:
        data = np.ascontiguousarray(array).tobytes()
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.buffer_views.append(view)
        pad = (-len(data)) % 4  # every view starts 4-byte aligned
        self.chunks.append(data + b"\0" * pad)
        self.size += len(data) + pad
        count = int(array.shape[0])
        accessor = {"bufferView": len(self.buffer_views) - 1, "componentType": component, "count": count, "type": kind}
        if bounds:
            # the spec wants the exact min/max of the stored values; float32 -> float is exact
            values = array.reshape(count, -1)
            accessor["min"] = [_json_number(x) for x in values.min(axis=0)]
            accessor["max"] = [_json_number(x) for x in values.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def binary(self) -> bytes:
        return b"".join(self.chunks)


def _json_number(x):
    return int(x) if np.issubdtype(type(x), np.integer) else float(x)


def _glb_bytes(document: dict, binary: bytes) -> bytes:
    text = json.dumps(document, separators=(",", ":")).encode("utf-8")
    text += b" " * ((-len(text)) % 4)
    binary += b"\0" * ((-len(binary)) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return b"".join(
        [
            struct.pack("<III", _GLB_MAGIC, _GLB_VERSION, total),
            struct.pack("<II", len(text), _CHUNK_JSON),
            text,
            struct.pack("<II", len(binary), _CHUNK_BIN),
            binary,
        ]
    )


def write_glb(
    path,
    mesh: Mesh,
    frames,
    frame_rate: float,
    *,
    tolerance: float = 0.01,
    max_targets: int = 64,
    morph_normals: bool = True,
    meters_per_unit: float = 1.0,
    name: str = "facedrive",
) -> GlbReport:
    """Write an animation as a glTF 2.0 binary (``.glb``) with morph targets.

    The file holds one triangle mesh (``mesh.triangles()``, one glTF vertex per mesh vertex,
    in mesh order) with base positions ``mesh.vertices`` and vertex normals, K morph targets
    found by a truncated SVD of the displacements ``frames - mesh.vertices`` (see the module
    notes), and one animation whose LINEAR sampler sets the morph weights at the frame times
    ``f / frame_rate``. Target names go to ``mesh.extras.targetNames``, which Blender and
    three.js show as shape-key / morph names. Texture coordinates are not written: glTF
    keeps one UV per vertex, so the mesh would have to be split at UV seams, breaking the
    one-vertex-per-mesh-vertex order.

    Parameters
    ----------
    path : str or Path
        Output file, ending in ``.glb``; written atomically.
    mesh : Mesh
        The animated mesh; its vertices are the base (rest) shape.
    frames : (F, N, 3) array
        Vertex positions of each frame; an (N, 3) array is one frame.
    frame_rate : float
        Frames per second.
    tolerance : float, optional
        Largest allowed distance, in mesh units, between an input vertex and its
        reconstruction in any frame; fewer targets are used when they suffice.
    max_targets : int, optional
        Most morph targets to write, the ``"offset"`` target included. When the tolerance
        needs more, the file keeps this many and a ``UserWarning`` names the error reached.
    morph_normals : bool, optional
        Also write per-target NORMAL displacements (normals of each target shape minus the
        base normals, as DCC tools export shape keys), so lighting follows the motion.
    meters_per_unit : float, optional
        glTF units are metres; the mesh node is scaled by this factor (0.01 for a mesh in
        centimetres such as ICT-FaceKit). The stored vertex data stay in mesh units.
    name : str, optional
        Name of the mesh, node and animation.

    Returns
    -------
    GlbReport
        Target count and the reconstruction error reached.

    Raises
    ------
    FaceDriveError
        On a wrong suffix, frames of the wrong shape or with non-finite values, or a
        non-positive frame rate, tolerance or target count.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export import write_glb
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> frames = mesh.vertices + np.linspace(0, 1, 5)[:, None, None] * [0, 0, 1]
    >>> report = write_glb("/tmp/tri.glb", mesh, frames, 25.0)  # doctest: +SKIP
    >>> report.n_targets, report.max_error < 0.01  # doctest: +SKIP
    (2, True)
    """
    path = Path(path)
    _checked_suffix(path, (".glb",), "glTF binary")
    mesh = as_mesh(mesh, name="mesh")
    frames = _checked_frames(mesh, frames)
    rate = positive_number(frame_rate, "frame_rate")
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise FaceDriveError(f"tolerance: expected a positive distance in mesh units, got {tolerance!r}")
    if int(max_targets) != max_targets or max_targets < 1:
        raise FaceDriveError(f"max_targets: expected an integer >= 1, got {max_targets!r}")
    if not (np.isfinite(meters_per_unit) and meters_per_unit > 0):
        raise FaceDriveError(f"meters_per_unit: expected a positive scale, got {meters_per_unit!r}")

    base = mesh.vertices
    triangles = mesh.triangles()
    offset, weights, modes = _compress(frames - base, float(tolerance), int(max_targets) - 1)
    targets = np.concatenate([offset[None], modes]).astype(np.float32)
    weights = np.concatenate([np.ones((len(frames), 1)), weights], axis=1)
    weights = np.clip(weights.astype(np.float32), 0.0, 1.0)
    target_names = [_OFFSET_TARGET] + [f"mode_{k:02d}" for k in range(1, len(targets))]

    base32 = base.astype(np.float32)
    rebuilt = base32.astype(np.float64)[None] + np.tensordot(
        weights.astype(np.float64), targets.astype(np.float64), axes=1
    )
    distance = np.linalg.norm(rebuilt - frames, axis=2)
    max_error, rms_error = float(distance.max()), float(np.sqrt((distance**2).mean()))
    if max_error > tolerance:
        warnings.warn(
            f"{path}: {len(targets)} morph targets reach a largest vertex error of {max_error:.4g}, "
            f"above tolerance {tolerance:g}; raise max_targets for a closer fit",
            UserWarning,
            stacklevel=2,
        )

    builder = _BinaryBuilder()
    attributes = {"POSITION": builder.add(base32, "VEC3", _FLOAT, target=_ARRAY_BUFFER, bounds=True)}
    base_normals = _vertex_normals(base[None], triangles)[0]
    attributes["NORMAL"] = builder.add(base_normals.astype(np.float32), "VEC3", _FLOAT, target=_ARRAY_BUFFER)
    if morph_normals:
        # target k's normal delta: normals with the target applied minus those without it
        with_offset = base + targets[0]
        shapes = np.concatenate([with_offset[None], with_offset[None] + targets[1:]])
        normals = _vertex_normals(shapes, triangles)
        normal_deltas = np.concatenate(
            [normals[:1] - base_normals[None], normals[1:] - normals[:1]]
        ).astype(np.float32)
    primitive_targets = []
    for k, target in enumerate(targets):
        entry = {"POSITION": builder.add(target, "VEC3", _FLOAT, target=_ARRAY_BUFFER, bounds=True)}
        if morph_normals:
            entry["NORMAL"] = builder.add(normal_deltas[k], "VEC3", _FLOAT, target=_ARRAY_BUFFER)
        primitive_targets.append(entry)
    # uint16 indices when they fit; 65535 is the primitive-restart value, so it may not occur
    index_type, index_code = (np.uint16, _UINT16) if mesh.n_vertices <= 65535 else (np.uint32, _UINT32)
    indices = builder.add(triangles.astype(index_type).ravel(), "SCALAR", index_code, target=_ELEMENT_ARRAY_BUFFER)
    times = (np.arange(len(frames)) / rate).astype(np.float32)
    time_accessor = builder.add(times, "SCALAR", _FLOAT, bounds=True)
    weight_accessor = builder.add(weights.ravel(), "SCALAR", _FLOAT)

    node = {"name": name, "mesh": 0}
    if meters_per_unit != 1.0:
        node["scale"] = [float(meters_per_unit)] * 3
    document = {
        "asset": {"version": "2.0", "generator": "facedrive"},
        "scene": 0,
        "scenes": [{"name": name, "nodes": [0]}],
        "nodes": [node],
        "meshes": [
            {
                "name": name,
                "primitives": [
                    {
                        "attributes": attributes,
                        "indices": indices,
                        "material": 0,
                        "mode": _TRIANGLES,
                        "targets": primitive_targets,
                    }
                ],
                "weights": [0.0] * len(targets),
                "extras": {"targetNames": target_names},
            }
        ],
        "materials": [
            {
                "name": "skin",
                "pbrMetallicRoughness": {
                    "baseColorFactor": [0.85, 0.72, 0.64, 1.0],
                    "metallicFactor": 0.0,
                    "roughnessFactor": 0.6,
                },
            }
        ],
        "animations": [
            {
                "name": name,
                "samplers": [{"input": time_accessor, "output": weight_accessor, "interpolation": "LINEAR"}],
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
            }
        ],
        "accessors": builder.accessors,
        "bufferViews": builder.buffer_views,
        "buffers": [{"byteLength": builder.size}],
    }
    data = _glb_bytes(document, builder.binary())
    atomic_write(path, lambda tmp: tmp.write_bytes(data))
    return GlbReport(path, len(frames), len(targets), max_error, rms_error, float(tolerance), len(data))


# ----------------------------------------------------------------------------- GLB reading

_NUMPY_TYPE = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


def _read_accessor(document: dict, binary: bytes, index: int) -> np.ndarray:
    """An accessor's values as a (count, width) float64 array (strided views allowed)."""
    accessor = document["accessors"][index]
    view = document["bufferViews"][accessor["bufferView"]]
    dtype = np.dtype(_NUMPY_TYPE[accessor["componentType"]])
    width, count = _WIDTH[accessor["type"]], accessor["count"]
    row_bytes = dtype.itemsize * width
    stride = view.get("byteStride", row_bytes)
    offset = view.get("byteOffset", 0) + accessor.get("byteOffset", 0)
    raw = np.frombuffer(binary, dtype=np.uint8, count=stride * (count - 1) + row_bytes, offset=offset)
    rows = np.lib.stride_tricks.as_strided(raw, (count, row_bytes), (stride, 1))
    return np.ascontiguousarray(rows).view(dtype).reshape(count, width).astype(np.float64)


def read_glb(path) -> GlbAnimation:
    """Read the morph-target animation of a GLB file's first mesh.

    Reads what :func:`write_glb` writes, and any GLB whose first mesh's first triangle
    primitive has morph targets animated by a ``weights`` channel (the first such
    animation; an unanimated mesh gives its default weights as one frame).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    GlbAnimation
        Base positions, triangles, targets and the weights at the key frames;
        ``.frames`` rebuilds the vertex positions.

    Raises
    ------
    FaceDriveError
        If the file is missing or not a GLB file of that kind.

    Examples
    --------
    >>> from facedrive.export import read_glb
    >>> animation = read_glb("/tmp/tri.glb")  # doctest: +SKIP
    >>> animation.frames.shape  # doctest: +SKIP
    (5, 3, 3)
    """
    path = Path(path)
    if not path.is_file():
        raise FaceDriveError(f"{path}: no such file")
    data = path.read_bytes()
    if len(data) < 20 or struct.unpack_from("<I", data)[0] != _GLB_MAGIC:
        raise FaceDriveError(f"{path}: not a glTF binary (GLB) file")
    try:
        json_length, _ = struct.unpack_from("<II", data, 12)
        document = json.loads(data[20 : 20 + json_length])
        start = 20 + json_length
        bin_length, _ = struct.unpack_from("<II", data, start)
        binary = data[start + 8 : start + 8 + bin_length]
        mesh_doc = document["meshes"][0]
        primitive = mesh_doc["primitives"][0]
        positions = _read_accessor(document, binary, primitive["attributes"]["POSITION"])
        triangles = _read_accessor(document, binary, primitive["indices"]).astype(np.int64).reshape(-1, 3)
        targets = np.zeros((0,) + positions.shape)
        if primitive.get("targets"):
            targets = np.stack([_read_accessor(document, binary, t["POSITION"]) for t in primitive["targets"]])
        default_names = [f"target_{k}" for k in range(len(targets))]
        names = tuple(mesh_doc.get("extras", {}).get("targetNames", default_names))
        times = np.zeros(1)
        weights = np.asarray([mesh_doc.get("weights", [0.0] * len(targets))], dtype=np.float64)
        mesh_nodes = {i for i, node in enumerate(document.get("nodes", [])) if node.get("mesh") == 0}
        channels = [
            (animation, channel)
            for animation in document.get("animations", [])
            for channel in animation["channels"]
            if channel["target"].get("path") == "weights" and channel["target"].get("node") in mesh_nodes
        ]
        if channels:
            animation, channel = channels[0]
            sampler = animation["samplers"][channel["sampler"]]
            times = _read_accessor(document, binary, sampler["input"]).ravel()
            values = _read_accessor(document, binary, sampler["output"]).ravel()
            if sampler.get("interpolation", "LINEAR") == "CUBICSPLINE":
                values = values.reshape(len(times), 3, len(targets))[:, 1]  # (in-tangent, value, out-tangent)
            weights = values.reshape(len(times), len(targets))
    except (KeyError, IndexError, ValueError, struct.error, TypeError) as exc:
        raise FaceDriveError(
            f"{path}: not a GLB file with a morph-target mesh ({exc.__class__.__name__}: {exc})"
        ) from None
    return GlbAnimation(positions, triangles, targets, names, times, weights)


# ----------------------------------------------------------------------------- sequences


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
