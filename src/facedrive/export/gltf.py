"""Animation export to glTF 2.0 binary (GLB): morph targets, UVs, quantized by default.

A driven animation is a sequence of frames ``X_f`` (F, N, 3) on one mesh. glTF has no
per-frame vertex streams, but it has morph targets: a frame is ``base + sum_k w_fk T_k``.

Targets. :func:`write_glb` finds them by a truncated SVD of the displacements
``D_f = X_f - base`` (an affine rank-K fit ``D ≈ 1 mu^T + W V^T``, the Eckart-Young optimum
for the mean-centred data). K is the smallest count whose largest vertex error, over every
vertex of every frame and measured on what the file stores (its rounding included), is at
most ``max_error``: by default :data:`GLB_MAX_ERROR_M` (1 mm) in the mesh's units, which is
what a user sees when the file is compared with the exact frames. The RMS error is a lower
bound of the largest, so the search starts where the RMS reaches the bound and bisects up to
the cap. An RMS bound (``error_scale``, e.g. :func:`noise_scale`, the RMS size of the take's
temporally white modes) can be asked for as well; measured against the ground truth it
drops marker noise (docs/benchmarks/outputs.md), but it leaves rare local motion out. A cap
(``max_targets``, :data:`GLB_MAX_TARGETS`) bounds the file, and ``targets=K`` asks for
exactly K modes.

The weights are mapped affinely into [0, 1] and the constant part becomes one extra target,
``"offset"``, held at weight 1: every weight then lies in the default shape-key slider range
(Blender widens a slider's range from the first key frame only and clamps to it). Modes are
named ``motion_01`` ... by the share of the motion they carry; a rig fit
(:mod:`facedrive.export.rig`) writes the rig's own names through :func:`write_morph_glb`.

UVs. glTF keeps one UV per vertex, so a vertex on a UV seam becomes several glTF vertices.
The first N glTF vertices are the mesh's vertices in file order; glTF vertex ``N + j`` is a
copy of file vertex ``seamVertices[j]``, listed in the mesh's
``extras.facedrive.seamVertices`` (no sidecar file: any JSON reader finds it). So the file
order is always ``positions[:N]``.

Quantization. By default the file uses KHR_mesh_quantization: positions and target
displacements as normalized int16 dequantized by the node transform, normals as
normalized int8. Blender 3.4 (Debian) and three.js read it; the error it adds is reported.
Determinism: mode signs are fixed (largest component positive) and all data are rounded to
the file's precision before the reported error is measured, so thread counts change the
bytes only where a value lies within rounding noise of a quantization step.
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError, non_negative_int, one_of, positive_int, positive_number
from ..files import atomic_write
from ..limits import load_json
from ..mesh import Mesh, as_mesh, triangulate, vertex_normals  # noqa: F401 (vertex_normals re-exported)
from ._frames import _checked_frames, _checked_suffix

__all__ = [
    "GlbReport",
    "GlbAnimation",
    "write_glb",
    "write_morph_glb",
    "morph_basis",
    "MorphBasis",
    "read_glb",
    "noise_scale",
    "vertex_normals",
    "GLB_MAX_TARGETS",
    "GLB_MAX_ERROR_M",
    "GLB_ENCODINGS",
    "WHITE_AUTOCORRELATION",
    "MIN_FRAMES_FOR_NOISE",
]

#: Default cap on the morph targets of :func:`write_glb`, the ``"offset"`` target included.
#: 128 lets the largest-error bound be met on every measured take (the bundled noisy take
#: needs 74 to 80, real takes 30 to 40; docs/benchmarks/outputs.md) and keeps clients
#: usable (three.js packs targets into one texture array; Blender's shape-key panel).
GLB_MAX_TARGETS = 128
#: Default bound on the largest vertex error of the morph basis against the exact frames, in
#: metres (converted to the mesh's units through ``meters_per_unit``): 1 mm.
GLB_MAX_ERROR_M = 0.001
#: Vertex-data encodings: ``"quantized"`` (KHR_mesh_quantization, the default, read by
#: Blender 3.4 and three.js), ``"float"`` (plain float32, read by every glTF client) and
#: ``"meshopt"`` (quantized, then EXT_meshopt_compression: for the web; three.js reads it with
#: its MeshoptDecoder, Blender 3.4 cannot; needs the ``meshopt`` package).
GLB_ENCODINGS = ("quantized", "float", "meshopt")

_BYTE, _SHORT, _UINT16, _UINT32, _FLOAT = 5120, 5122, 5123, 5125, 5126
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TRIANGLES = 4
_GLB_MAGIC, _GLB_VERSION = 0x46546C67, 2
_CHUNK_JSON, _CHUNK_BIN = 0x4E4F534A, 0x004E4942
_OFFSET_TARGET = "offset"
_QUANTIZATION = "KHR_mesh_quantization"
_MESHOPT = "EXT_meshopt_compression"


@dataclass(frozen=True)
class GlbReport:
    """What :func:`write_glb` or :func:`write_morph_glb` wrote.

    Attributes
    ----------
    path : Path
    n_frames : int
    n_targets : int
        Morph targets in the file, the ``"offset"`` target included.
    n_vertices : int
        glTF vertices: the mesh's plus the copies made at UV seams.
    max_error, rms_error : float
        Largest and RMS per-vertex distance, over all frames, between the input frames and
        the frames the file rebuilds from its stored (rounded) data, in mesh units.
    error_scale : float or None
        The RMS error the target count was chosen to stay below (None when none was asked).
    encoding : str
        One of :data:`GLB_ENCODINGS`.
    file_bytes : int
    seconds : float
        Wall time to build and write the file.
    error_bound : float or None
        The largest vertex error the target count was chosen to stay below, in mesh units
        (None when the count was given or the targets are a rig's).
    """

    path: Path
    n_frames: int
    n_targets: int
    n_vertices: int
    max_error: float
    rms_error: float
    error_scale: float | None
    encoding: str
    file_bytes: int
    seconds: float
    error_bound: float | None = None


@dataclass(frozen=True)
class GlbAnimation:
    """A morph-target animation read back from a GLB file by :func:`read_glb`.

    Attributes
    ----------
    positions : (G, 3) float64
        Base vertex positions in the mesh's units (node transform and quantization undone).
    triangles : (T, 3) int64
    targets : (K, G, 3) float64
        Morph target POSITION displacements.
    target_names : tuple of str
    times : (F,) float64
        Key frame times in seconds.
    weights : (F, K) float64
        Morph weights at the key frames.
    uv : (G, 2) float64 or None
        TEXCOORD_0 as stored (glTF's v axis points down).
    n_file_vertices : int
        N: glTF vertices ``0..N-1`` are the mesh's in file order (G when the file says nothing).
    seam_vertices : (G - N,) int64
        The file vertex each seam copy duplicates.
    """

    positions: np.ndarray
    triangles: np.ndarray
    targets: np.ndarray
    target_names: tuple[str, ...]
    times: np.ndarray
    weights: np.ndarray
    uv: np.ndarray | None = None
    n_file_vertices: int = 0
    seam_vertices: np.ndarray | None = None

    @property
    def frames(self) -> np.ndarray:
        """Vertex positions at the key frames, (F, G, 3): ``base + sum_k w_fk T_k``."""
        return self.positions[None] + np.tensordot(self.weights, self.targets, axes=1)

    @property
    def file_frames(self) -> np.ndarray:
        """The key frames in the mesh's file order, (F, N, 3)."""
        return self.frames[:, : self.n_file_vertices or len(self.positions)]


# ----------------------------------------------------------------------------- geometry


def _split_at_uv_seams(mesh: Mesh):
    """glTF vertices for a mesh with per-corner UVs.

    Returns ``(triangles (T, 3) in glTF vertices, seam_vertices (S,), uv (N + S, 2) or None)``:
    glTF vertex i < N is file vertex i with its first UV; vertex N + j copies file vertex
    ``seam_vertices[j]`` with another UV.
    """
    triangles = mesh.triangles()
    n = mesh.n_vertices
    if mesh.uv is None or mesh.face_uv is None:
        return triangles, np.zeros(0, dtype=np.int64), None
    corner_uv = triangulate(mesh.face_uv)
    if corner_uv.shape != triangles.shape:
        return triangles, np.zeros(0, dtype=np.int64), None
    vertex, uv_index = triangles.ravel(), corner_uv.ravel()
    pair = vertex * len(mesh.uv) + uv_index
    unique_pairs, first_corner, corner_to_pair = np.unique(pair, return_index=True, return_inverse=True)
    pair_vertex = unique_pairs // len(mesh.uv)
    # the pair seen first (in corner order) for each vertex keeps the file index; the others are copies
    order = np.lexsort((first_corner, pair_vertex))
    is_primary = np.zeros(len(unique_pairs), dtype=bool)
    is_primary[order[np.r_[True, pair_vertex[order][1:] != pair_vertex[order][:-1]]]] = True
    copies = np.flatnonzero(~is_primary)
    copies = copies[np.argsort(first_corner[copies], kind="stable")]
    gltf_index = np.empty(len(unique_pairs), dtype=np.int64)
    gltf_index[is_primary] = pair_vertex[is_primary]
    gltf_index[copies] = n + np.arange(len(copies))
    uv = np.zeros((n + len(copies), 2))
    uv[gltf_index] = mesh.uv[unique_pairs % len(mesh.uv)]
    return gltf_index[corner_to_pair].reshape(-1, 3), pair_vertex[copies], uv


# ----------------------------------------------------------------------------- target basis


#: A mode whose weight curve has a lag-1 autocorrelation below this is counted as noise: real
#: facial motion sampled at mocap rates persists from frame to frame (autocorrelation near 1),
#: independent per-frame error does not (near 0); 0.5 is the midpoint.
WHITE_AUTOCORRELATION = 0.5
#: Below this many frames the test cannot tell noise from motion (white noise's lag-1
#: autocorrelation has a standard deviation of about 1/sqrt(F), and 3/sqrt(F) < 0.5 needs
#: F > 36), so nothing counts as noise and the modes are kept up to the cap.
MIN_FRAMES_FOR_NOISE = 37


def _spectrum(centred: np.ndarray):
    """Eigenvalues (descending, >= 0), eigenvectors of the F x F Gram matrix, and the rank."""
    # the SVD through the Gram matrix: F is far below 3N and only leading modes are kept;
    # eigenvalues below 1e-6 of the largest are rounding noise and count as zero; the Gram
    # product runs in float32 (half the time of float64, and its rounding, 1e-7 of the largest
    # eigenvalue, is far below the noise modes it has to resolve)
    single = centred.astype(np.float32)
    eigenvalues, eigenvectors = np.linalg.eigh((single @ single.T).astype(np.float64))
    eigenvalues, eigenvectors = np.clip(eigenvalues[::-1], 0.0, None), eigenvectors[:, ::-1]
    rank = int(np.sum(eigenvalues > eigenvalues[0] * 1e-6)) if eigenvalues[0] > 0 else 0
    return eigenvalues, eigenvectors, rank


def _white_energy(eigenvalues: np.ndarray, eigenvectors: np.ndarray, rank: int) -> float:
    """Summed variance of the modes whose weight curves are temporally white (noise)."""
    if rank == 0 or len(eigenvectors) < MIN_FRAMES_FOR_NOISE:
        return 0.0
    curves = eigenvectors[:, :rank]
    autocorrelation = (curves[1:] * curves[:-1]).sum(axis=0) / (curves * curves).sum(axis=0)
    # modes past the numerical rank are rounding-level noise too: all but the persistent modes
    return float(eigenvalues.sum() - eigenvalues[:rank][autocorrelation >= WHITE_AUTOCORRELATION].sum())


def noise_scale(frames) -> float:
    """The animation's own error scale: RMS per-vertex size of its temporally white part.

    The displacements' principal modes whose weight curves do not persist from one frame to
    the next (lag-1 autocorrelation below :data:`WHITE_AUTOCORRELATION`) are what marker
    noise leaves in a driven take; this is the RMS vertex distance they make up. A morph
    basis that reaches this error keeps the motion and drops (most of) the noise.

    Parameters
    ----------
    frames : (F, N, 3) array

    Returns
    -------
    float
        In the frames' units; 0 for fewer than :data:`MIN_FRAMES_FOR_NOISE` frames.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.export import noise_scale
    >>> rng = np.random.default_rng(0)
    >>> smooth = np.sin(np.linspace(0, 6, 300))[:, None, None] * rng.normal(size=(1, 40, 3))
    >>> noisy = smooth + rng.normal(0, 0.01, (300, 40, 3))
    >>> round(float(noise_scale(noisy) / (0.01 * np.sqrt(3))), 1)
    1.0
    """
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 3 or len(frames) < MIN_FRAMES_FOR_NOISE:
        return 0.0
    f, n, _ = frames.shape
    flat = frames.reshape(f, 3 * n)
    eigenvalues, eigenvectors, rank = _spectrum(flat - flat.mean(axis=0))
    return float(np.sqrt(_white_energy(eigenvalues, eigenvectors, rank) / (f * n)))


def _affine_basis(mean, modes, scores):
    """Offset (3N,), weights (F, K) in [0, 1] and targets (K, 3N) from orthonormal modes and their scores."""
    k = len(modes)
    # a mode's sign is arbitrary: make its largest component positive, so the file does not
    # depend on which sign the eigensolver returned
    flip = np.sign(modes[np.arange(k), np.abs(modes).argmax(axis=1)]) if k else np.ones(0)
    modes, scores = modes * flip[:, None], scores * flip
    low, high = scores.min(axis=0), scores.max(axis=0)
    span = np.where(high > low, high - low, 1.0)
    return mean + low @ modes, (scores - low) / span, modes * span[:, None]


def _float32_storage(base, targets):
    """What a float32 file keeps of the base (N, 3) and the targets (K, N, 3)."""
    return base.astype(np.float32).astype(np.float64), targets.astype(np.float32).astype(np.float64)


def _quantized_storage(base, targets):
    """What a KHR_mesh_quantization file keeps of the base (N, 3) and the targets (K, N, 3)."""
    base_codes, target_codes, centre, scale = _quantize_positions(base, targets)
    return centre + base_codes * (scale / 32767.0), target_codes * (scale / 32767.0)


#: Values (frames x 3N) the largest-error check rebuilds at a time: bounds its memory (32 MB).
_ERROR_CHUNK_VALUES = 1 << 22


def _largest_error(shift, stored_targets, weights, displacements) -> float:
    """Largest vertex distance between ``displacements`` and ``shift + weights @ stored_targets``.

    ``displacements`` (F, 3N) float32 are the frames minus the rest shape, ``shift`` (3N,) what
    the file's rounding moves the rest shape by, ``stored_targets`` (K, N, 3) as the file keeps
    them; float32 throughout (displacements of a few cm round at 1e-6 cm, far below any bound).
    """
    f, n3 = displacements.shape
    flat_targets = stored_targets.reshape(len(stored_targets), n3).astype(np.float32)
    weights32 = weights.astype(np.float32)
    shift32 = shift.astype(np.float32)
    chunk = max(1, _ERROR_CHUNK_VALUES // n3)
    largest = 0.0
    for start in range(0, f, chunk):  # chunks of frames, each one matrix product
        residual = weights32[start:start + chunk] @ flat_targets
        residual += shift32
        residual -= displacements[start:start + chunk]
        residual *= residual
        squared = residual[:, 0::3] + residual[:, 1::3] + residual[:, 2::3]
        largest = max(largest, float(squared.max()))
    return float(np.sqrt(largest))


def _first_reached(values: np.ndarray, bound: float, default: int) -> int:
    # compared with a rounding margin, or the count would depend on the eigensolver's threads
    reached = values <= bound * (1.0 + 1e-9)
    return int(np.argmax(reached)) if reached.any() else default


def _target_basis(base: np.ndarray, frames: np.ndarray, n_modes: int | None, error_scale: float | None,
                  max_error: float | None, max_modes: int, storage=_float32_storage):
    """Affine truncated SVD of the displacements ``frames - base`` (F, N, 3).

    Returns ``offset (N, 3)``, ``weights (F, K)`` in [0, 1] and ``modes (K, N, 3)`` with
    ``frames - base ≈ offset + weights @ modes``. K is ``n_modes`` when given, else the
    smallest count (at most ``max_modes``) that meets the bounds given: an RMS vertex error of
    at most ``error_scale``, and a largest vertex error, over every vertex of every frame, of
    at most ``max_error`` for what ``storage(base, targets)`` keeps (the file's rounding).
    """
    f, n, _ = frames.shape
    flat = (frames - base).reshape(f, 3 * n)
    mean = flat.mean(axis=0)
    centred = flat - mean
    del flat
    eigenvalues, eigenvectors, rank = _spectrum(centred)
    top = min(rank, max_modes if n_modes is None else n_modes)
    singular = np.sqrt(eigenvalues[:top])
    modes = (eigenvectors[:, :top].T @ centred) / singular[:, None]
    scores = eigenvectors[:, :top] * singular
    centred += mean
    displacements = centred.astype(np.float32)  # for the largest-error check
    del centred

    def basis(k):
        offset, weights, targets = _affine_basis(mean, modes[:k], scores[:, :k])
        return offset.reshape(n, 3), weights, targets.reshape(k, n, 3)

    if n_modes is None:
        # RMS vertex error after k modes, from the discarded energy (Eckart-Young); it is a
        # lower bound of the largest error, so no count below it can meet max_error
        discarded = np.concatenate([np.cumsum(eigenvalues[::-1])[::-1], [0.0]])
        rms_after = np.sqrt(discarded / (f * n))[:top + 1]
        n_modes = max(_first_reached(rms_after, bound, top) for bound in (error_scale, max_error, np.inf)
                      if bound is not None)
        if max_error is not None and n_modes < top:

            def meets(k):
                offset, weights, targets = basis(k)
                stored_base, stored_targets = storage(base, np.concatenate([offset[None], targets]))
                largest = _largest_error((stored_base - base).ravel(), stored_targets,
                                         np.concatenate([np.ones((f, 1)), weights], axis=1), displacements)
                return largest <= max_error

            # doubling from the RMS count, then bisection: the largest error falls with the count,
            # though not strictly, so the count found meets the bound and the one below it does not
            # (doubling first keeps the checks, each a product of the frames by k targets, small)
            if not meets(n_modes):
                low, high = n_modes, min(top, max(2 * n_modes, n_modes + 1))
                met = meets(high)
                while not met and high < top:
                    low, high = high, min(top, 2 * high)
                    met = meets(high)
                n_modes = high  # top, unmet, when the cap stops the search
                if met:
                    while n_modes - low > 1:
                        middle = (low + n_modes) // 2
                        low, n_modes = (low, middle) if meets(middle) else (middle, n_modes)
    return basis(min(n_modes, top))


# ----------------------------------------------------------------------------- binary layout


class _BinaryBuilder:
    """Accumulates accessors, buffer views and the binary chunk of a glTF file.

    With ``compress``, vertex and index views are stored EXT_meshopt_compression-encoded in
    the binary chunk (buffer 0); their uncompressed layout lives in a fallback buffer 1 that
    has no data (the extension is required, so no reader needs it).
    """

    def __init__(self, compress: bool = False) -> None:
        self.chunks: list[bytes] = []
        self.size = 0
        self.fallback_size = 0
        self.buffer_views: list[dict] = []
        self.accessors: list[dict] = []
        self.compress = compress
        if compress:
            try:
                import meshopt
            except ImportError:
                raise FaceDriveError('encoding="meshopt" needs the meshopt package: pip install meshopt') from None
            self._meshopt = meshopt

    def _append(self, data: bytes) -> int:
        offset = self.size
        self.chunks.append(data + b"\0" * ((-len(data)) % 4))  # every view starts 4-byte aligned
        self.size += len(self.chunks[-1])
        return offset

    def _view(self, stored: np.ndarray, target, stride_pad: int) -> dict:
        data = np.ascontiguousarray(stored).tobytes()
        stride = stored.shape[1] * stored.dtype.itemsize if stored.ndim == 2 else stored.dtype.itemsize
        if not (self.compress and target is not None):
            view = {"buffer": 0, "byteOffset": self._append(data), "byteLength": len(data)}
            if stride_pad:
                view["byteStride"] = stride
        else:
            # meshopt's vertex codec wants 4-byte multiples: compress only such views
            indices = target == _ELEMENT_ARRAY_BUFFER
            mode = "TRIANGLES" if indices else "ATTRIBUTES"
            rows = stored.ravel() if indices else np.ascontiguousarray(stored).view(np.uint8).reshape(len(stored), -1)
            packed = self._meshopt.encode_gltf_buffer(rows, mode)
            view = {"buffer": 1, "byteOffset": self.fallback_size, "byteLength": len(data)}
            if not indices:
                view["byteStride"] = stride
            view["extensions"] = {_MESHOPT: {"buffer": 0, "byteOffset": self._append(packed), "byteLength": len(packed),
                                             "byteStride": stride, "count": int(len(rows)), "mode": mode}}
            self.fallback_size += len(data) + (-len(data)) % 4
        if target is not None:
            view["target"] = target
        return view

    def add(self, array: np.ndarray, kind: str, component: int, *, target=None, bounds=False,
            normalized=False, stride_pad: int = 0) -> int:
        """Append ``array`` (count, width); ``stride_pad`` zero columns keep 4-byte vertex strides."""
        array = np.ascontiguousarray(array)
        rows = array.reshape(array.shape[0], -1)
        stored = np.concatenate([rows, np.zeros((len(rows), stride_pad), rows.dtype)], axis=1) if stride_pad else rows
        if target == _ELEMENT_ARRAY_BUFFER:
            stored = array.ravel()
        elif self.compress and target is not None and (stored.shape[1] * stored.dtype.itemsize) % 4:
            raise FaceDriveError("internal: a compressed vertex view needs a stride that is a multiple of 4")
        self.buffer_views.append(self._view(stored, target, stride_pad))
        accessor = {"bufferView": len(self.buffer_views) - 1, "componentType": component,
                    "count": int(len(rows)), "type": kind}
        if normalized:
            accessor["normalized"] = True
        if bounds:
            # the exact min/max of the stored values (for integers: the integers themselves)
            accessor["min"] = [_json_number(x) for x in rows.min(axis=0)]
            accessor["max"] = [_json_number(x) for x in rows.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def binary(self) -> bytes:
        return b"".join(self.chunks)

    def buffers(self) -> list[dict]:
        buffers = [{"byteLength": self.size}]
        if self.compress:
            buffers.append({"byteLength": self.fallback_size, "extensions": {_MESHOPT: {"fallback": True}}})
        return buffers


def _json_number(x):
    return int(x) if np.issubdtype(type(x), np.integer) else float(x)


def _glb_bytes(document: dict, binary: bytes) -> bytes:
    text = json.dumps(document, separators=(",", ":")).encode("utf-8")
    text += b" " * ((-len(text)) % 4)
    binary += b"\0" * ((-len(binary)) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return b"".join([struct.pack("<III", _GLB_MAGIC, _GLB_VERSION, total), struct.pack("<II", len(text), _CHUNK_JSON),
                     text, struct.pack("<II", len(binary), _CHUNK_BIN), binary])


def _quantize_positions(base: np.ndarray, targets: np.ndarray):
    """int16 codes for base positions and target displacements under one uniform scale.

    Returns ``(base_codes, target_codes, centre (3,), scale)`` with
    ``base ≈ centre + scale * codes / 32767`` and ``target ≈ scale * codes / 32767``.
    """
    low, high = base.min(axis=0), base.max(axis=0)
    centre = (low + high) / 2.0
    reach = max(float(np.abs(base - centre).max()), float(np.abs(targets).max()) if targets.size else 0.0, 1e-12)
    scale = reach
    base_codes = np.clip(np.rint((base - centre) / scale * 32767.0), -32767, 32767).astype(np.int16)
    target_codes = np.clip(np.rint(targets / scale * 32767.0), -32767, 32767).astype(np.int16)
    return base_codes, target_codes, centre, scale


def _unit_codes(values: np.ndarray) -> np.ndarray:
    """Normalized int8 codes of values in [-1, 1] (clipped)."""
    return np.clip(np.rint(values * 127.0), -127, 127).astype(np.int8)


def _progress_step(progress, label: str, done: int, total: int) -> None:
    if progress is not None:
        progress(label, done, total)


def write_morph_glb(
    path,
    mesh: Mesh,
    targets,
    weights,
    frame_rate: float,
    *,
    target_names=None,
    encoding: str = "quantized",
    morph_normals: bool = True,
    meters_per_unit: float = 1.0,
    name: str = "facedrive",
    progress=None,
    frames=None,
    error_scale: float | None = None,
    error_bound: float | None = None,
    started: float | None = None,
) -> GlbReport:
    """Write a mesh, morph targets and their weight curves as a glTF 2.0 binary (``.glb``).

    The mesh is split only at UV seams (see the module notes); ``extras.targetNames`` holds
    the target names, which Blender and three.js show as shape-key / morph names; one
    animation's LINEAR sampler sets the weights at the frame times ``f / frame_rate``.

    Parameters
    ----------
    path : str or Path
        Output file, ending in ``.glb``; written atomically.
    mesh : Mesh
        Base (rest) shape, polygons and UVs.
    targets : (K, N, 3) array
        Morph target displacements in mesh units.
    weights : (F, K) array
        Weights per frame (not clipped: glTF allows any value).
    frame_rate : float
        Frames per second.
    target_names : sequence of str, optional
        Default ``target_00``, ``target_01``, ...
    encoding : {"quantized", "float"}
        See :data:`GLB_ENCODINGS`.
    morph_normals : bool
        Also write per-target NORMAL displacements, so lighting follows the motion.
    meters_per_unit : float
        glTF units are metres; the node is scaled by this (0.01 for a mesh in centimetres).
    name : str
        Name of the mesh, node and animation.
    progress : callable, optional
        ``progress(label, done, total)`` after each step.
    frames : (F, N, 3) array, optional
        The frames the file stands for: when given, the report measures the file against them.

    Returns
    -------
    GlbReport

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export import write_morph_glb
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> lift = np.array([[[0, 0, 1.0]] * 3])
    >>> report = write_morph_glb("/tmp/lift.glb", mesh, lift, [[0.0], [1.0]], 24.0, target_names=["lift"])
    >>> report.n_targets, report.n_frames
    (1, 2)
    """
    started = time.perf_counter() if started is None else started
    path = Path(path)
    _checked_suffix(path, (".glb",), "glTF binary")
    mesh = as_mesh(mesh, name="mesh")
    rate = positive_number(frame_rate, "frame_rate")
    positive_number(meters_per_unit, "meters_per_unit")

    encoding = one_of(encoding, GLB_ENCODINGS, "encoding")
    targets = np.asarray(targets, dtype=np.float64)
    n = mesh.n_vertices
    if targets.ndim != 3 or targets.shape[1:] != (n, 3):
        raise FaceDriveError(f"targets: expected shape (K, {n}, 3) for the {n}-vertex mesh, got {targets.shape}")
    weights = np.asarray(weights, dtype=np.float64)
    if weights.ndim != 2 or weights.shape[1] != len(targets) or len(weights) == 0:
        raise FaceDriveError(f"weights: expected shape (F, {len(targets)}) with F >= 1, got {weights.shape}")
    if not (np.isfinite(targets).all() and np.isfinite(weights).all()):
        raise FaceDriveError("targets, weights: hold NaN or infinite values")
    names = [f"target_{k:02d}" for k in range(len(targets))] if target_names is None else [str(s) for s in target_names]
    if len(names) != len(targets):
        raise FaceDriveError(f"target_names: {len(names)} names for {len(targets)} targets")

    triangles, seams, uv = _split_at_uv_seams(mesh)
    total_steps = 3
    base = mesh.vertices
    weights32 = weights.astype(np.float32)
    builder = _BinaryBuilder(compress=encoding == "meshopt")
    quantized = encoding in ("quantized", "meshopt")
    node = {"name": name, "mesh": 0}
    if quantized:
        base_codes, target_codes, centre, scale = _quantize_positions(base, targets)
        stored_base = centre + base_codes * (scale / 32767.0)
        stored_targets = target_codes * (scale / 32767.0)
        node["translation"] = [float(meters_per_unit * c) for c in centre]
        node["scale"] = [float(meters_per_unit * scale)] * 3
        attributes = {"POSITION": builder.add(_with_seams(base_codes, seams), "VEC3", _SHORT, target=_ARRAY_BUFFER,
                                              bounds=True, normalized=True, stride_pad=1)}
    else:
        stored_base = base.astype(np.float32).astype(np.float64)
        stored_targets = targets.astype(np.float32).astype(np.float64)
        if meters_per_unit != 1.0:
            node["scale"] = [float(meters_per_unit)] * 3
        attributes = {"POSITION": builder.add(_with_seams(base.astype(np.float32), seams), "VEC3", _FLOAT,
                                              target=_ARRAY_BUFFER, bounds=True)}
    _progress_step(progress, "GLB: positions", 1, total_steps)

    # normals from the stored shapes, on the split triangles so seams shade like the mesh
    gltf_base = _with_seams(stored_base, seams)
    base_normals = vertex_normals(gltf_base, triangles)
    normal_deltas = None
    if morph_normals and len(targets):
        # target k's normal delta: normals with target k applied (on top of the mean pose) minus without
        pose = gltf_base + np.tensordot(weights.mean(axis=0), _with_seams_k(stored_targets, seams), axes=1)
        normal_deltas = vertex_normals(pose[None] + _with_seams_k(stored_targets, seams), triangles) - vertex_normals(
            pose, triangles)[None]
    if quantized:
        attributes["NORMAL"] = builder.add(_unit_codes(base_normals), "VEC3", _BYTE, target=_ARRAY_BUFFER,
                                           normalized=True, stride_pad=1)
    else:
        attributes["NORMAL"] = builder.add(base_normals.astype(np.float32), "VEC3", _FLOAT, target=_ARRAY_BUFFER)
    if uv is not None:
        # glTF's v axis points down from the top of the image
        attributes["TEXCOORD_0"] = builder.add(np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1).astype(np.float32),
                                               "VEC2", _FLOAT, target=_ARRAY_BUFFER)
    primitive_targets = []
    for k in range(len(targets)):
        if quantized:
            entry = {"POSITION": builder.add(_with_seams(target_codes[k], seams), "VEC3", _SHORT, target=_ARRAY_BUFFER,
                                             bounds=True, normalized=True, stride_pad=1)}
            if normal_deltas is not None:
                entry["NORMAL"] = builder.add(_unit_codes(normal_deltas[k]), "VEC3", _BYTE, target=_ARRAY_BUFFER,
                                              normalized=True, stride_pad=1)
        else:
            entry = {"POSITION": builder.add(_with_seams(targets[k].astype(np.float32), seams), "VEC3", _FLOAT,
                                             target=_ARRAY_BUFFER, bounds=True)}
            if normal_deltas is not None:
                entry["NORMAL"] = builder.add(normal_deltas[k].astype(np.float32), "VEC3", _FLOAT,
                                              target=_ARRAY_BUFFER)
        primitive_targets.append(entry)
    _progress_step(progress, "GLB: targets", 2, total_steps)
    # uint16 indices when they fit; 65535 is the primitive-restart value, so it may not occur
    n_gltf = n + len(seams)
    index_type, index_code = (np.uint16, _UINT16) if n_gltf <= 65535 else (np.uint32, _UINT32)
    indices = builder.add(triangles.astype(index_type).ravel(), "SCALAR", index_code, target=_ELEMENT_ARRAY_BUFFER)
    times = (np.arange(len(weights)) / rate).astype(np.float32)
    time_accessor = builder.add(times, "SCALAR", _FLOAT, bounds=True)
    weight_accessor = builder.add(weights32.ravel(), "SCALAR", _FLOAT)

    primitive = {"attributes": attributes, "indices": indices, "material": 0, "mode": _TRIANGLES}
    if primitive_targets:
        primitive["targets"] = primitive_targets
    document = {
        "asset": {"version": "2.0", "generator": "facedrive"},
        "scene": 0,
        "scenes": [{"name": name, "nodes": [0]}],
        "nodes": [node],
        "meshes": [{"name": name, "primitives": [primitive], "weights": [0.0] * len(targets),
                    "extras": {"targetNames": names,
                               "facedrive": {"fileVertices": int(n), "seamVertices": [int(v) for v in seams],
                                             "metersPerUnit": float(meters_per_unit)}}}],
        "materials": [{"name": "skin", "pbrMetallicRoughness": {"baseColorFactor": [0.85, 0.72, 0.64, 1.0],
                                                                "metallicFactor": 0.0, "roughnessFactor": 0.6}}],
        "accessors": builder.accessors,
        "bufferViews": builder.buffer_views,
        "buffers": builder.buffers(),
    }
    if primitive_targets:
        document["animations"] = [{"name": name,
                                   "samplers": [{"input": time_accessor, "output": weight_accessor,
                                                 "interpolation": "LINEAR"}],
                                   "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]
    if quantized:
        extensions = [_QUANTIZATION] + ([_MESHOPT] if encoding == "meshopt" else [])
        document["extensionsUsed"] = extensions
        document["extensionsRequired"] = list(extensions)
    data = _glb_bytes(document, builder.binary())
    atomic_write(path, lambda tmp: tmp.write_bytes(data))
    _progress_step(progress, "GLB: written", 3, total_steps)

    max_error = rms_error = float("nan")
    if frames is not None:
        max_error, rms_error = _rebuild_error(stored_base, stored_targets, weights32, frames)
    return GlbReport(path, len(weights), len(targets), int(n_gltf), max_error, rms_error, error_scale, encoding,
                     len(data), time.perf_counter() - started, error_bound)


def _with_seams(values: np.ndarray, seams: np.ndarray) -> np.ndarray:
    """Per-vertex values (N, ...) extended by the seam copies (N + S, ...)."""
    return np.concatenate([values, values[seams]]) if len(seams) else values


def _with_seams_k(values: np.ndarray, seams: np.ndarray) -> np.ndarray:
    return np.concatenate([values, values[:, seams]], axis=1) if len(seams) else values


def _rebuild_error(stored_base, stored_targets, weights32, frames) -> tuple[float, float]:
    """Largest and RMS vertex distance between the frames and the file's rebuilt frames."""
    rebuilt = stored_base[None] + np.tensordot(weights32.astype(np.float64), stored_targets, axes=1)
    distance = np.sqrt(((rebuilt - frames) ** 2).sum(axis=2))
    return float(distance.max()), float(np.sqrt((distance**2).mean()))


def write_glb(
    path,
    mesh: Mesh,
    frames,
    frame_rate: float,
    *,
    targets: int | None = None,
    max_targets: int = GLB_MAX_TARGETS,
    error_scale: float | None = None,
    max_error: float | None = None,
    encoding: str = "quantized",
    morph_normals: bool = True,
    meters_per_unit: float = 1.0,
    name: str = "facedrive",
    progress=None,
) -> GlbReport:
    """Write an animation as a compact glTF 2.0 binary (``.glb``) with morph targets.

    The targets are the leading modes of the motion (see the module notes); the report gives
    the error of the written file against ``frames``, the exact animation.

    Parameters
    ----------
    path : str or Path
        Output file, ending in ``.glb``; written atomically.
    mesh : Mesh
        The animated mesh; its vertices are the base (rest) shape, its UVs are written.
    frames : (F, N, 3) array
        Vertex positions of each frame; an (N, 3) array is one frame.
    frame_rate : float
        Frames per second.
    targets : int, optional
        Motion modes to keep (the file then holds ``targets + 1`` targets with the offset);
        by default the smallest count whose file meets ``max_error`` (and ``error_scale``).
    max_targets : int
        Most morph targets, the ``"offset"`` target included (:data:`GLB_MAX_TARGETS`).
    error_scale : float, optional
        An RMS error, in mesh units, that the chosen modes must also reach (e.g.
        :func:`noise_scale` of the frames, to drop marker noise); none by default.
    max_error : float, optional
        The largest vertex error, over every vertex of every frame, that the file (its
        rounding included) may have against ``frames``, in mesh units; default
        :data:`GLB_MAX_ERROR_M` (1 mm) divided by ``meters_per_unit``. ``math.inf`` turns it off.
    encoding : {"quantized", "float"}
        See :data:`GLB_ENCODINGS`.
    morph_normals : bool
        Also write per-target NORMAL displacements, so lighting follows the motion.
    meters_per_unit : float
        glTF units are metres; the node is scaled by this (0.01 for a mesh in centimetres).
    name : str
        Name of the mesh, node and animation.
    progress : callable, optional
        ``progress(label, done, total)`` after each step.

    Returns
    -------
    GlbReport
        Target count, the file's error against ``frames``, size and time.

    Raises
    ------
    FaceDriveError
        On a wrong suffix, frames of the wrong shape or with non-finite values, or a bad
        frame rate, count, scale or encoding.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export import write_glb
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> frames = mesh.vertices + np.linspace(0, 1, 5)[:, None, None] * [0, 0, 1]
    >>> report = write_glb("/tmp/tri.glb", mesh, frames, 25.0)
    >>> report.n_targets, report.max_error < 1e-4
    (2, True)
    """
    started = time.perf_counter()
    path = Path(path)
    _checked_suffix(path, (".glb",), "glTF binary")
    mesh = as_mesh(mesh, name="mesh")
    frames = _checked_frames(mesh, frames)
    positive_number(frame_rate, "frame_rate")
    one_of(encoding, GLB_ENCODINGS, "encoding")
    basis = morph_basis(mesh, frames, targets=targets, max_targets=max_targets, error_scale=error_scale,
                        max_error=max_error, meters_per_unit=meters_per_unit,
                        _storage=_float32_storage if encoding == "float" else _quantized_storage)
    _progress_step(progress, "GLB: target basis", 0, 3)
    return write_morph_glb(path, mesh, basis.targets, basis.weights, frame_rate, target_names=basis.names,
                           encoding=encoding, morph_normals=morph_normals, meters_per_unit=meters_per_unit, name=name,
                           progress=progress, frames=frames, error_scale=basis.error_scale,
                           error_bound=basis.max_error, started=started)


@dataclass(frozen=True)
class MorphBasis:
    """Morph targets and weight curves standing for a whole animation (:func:`morph_basis`).

    Attributes
    ----------
    targets : (K, N, 3) float64
        Target displacements in mesh units; target 0 is the constant ``"offset"``.
    weights : (F, K) float64
        In [0, 1]; column 0 (the offset's) is 1 in every frame.
    names : tuple of str
        ``"offset"``, ``"motion_01"``, ... (modes by the share of the motion they carry).
    error_scale : float or None
        The RMS error the count was chosen to stay below (None when none was asked or
        ``targets`` was given).
    max_error : float or None
        The largest vertex error the count was chosen to stay below (None when ``targets``
        was given).
    """

    targets: np.ndarray
    weights: np.ndarray
    names: tuple[str, ...]
    error_scale: float | None
    max_error: float | None = None


def morph_basis(mesh: Mesh, frames, *, targets: int | None = None, max_targets: int = GLB_MAX_TARGETS,
                error_scale: float | None = None, max_error: float | None = None, meters_per_unit: float = 1.0,
                _storage=_float32_storage) -> MorphBasis:
    """The morph targets that :func:`write_glb` writes for an animation, for any morph-target format.

    The leading modes of the displacements from the mesh's rest shape, with their count
    chosen as described in the module notes, plus the constant ``"offset"`` target; every
    weight lies in [0, 1] (the default shape-key slider range of Blender, Maya and FBX).

    Parameters
    ----------
    mesh : Mesh
        Its vertices are the rest shape.
    frames : (F, N, 3) array
    targets : int, optional
        Motion modes to keep; by default the smallest count that meets ``max_error`` (and
        ``error_scale`` when given).
    max_targets : int
        Most targets, the offset included.
    error_scale : float, optional
        An RMS vertex error the modes must also reach, in mesh units (none by default).
    max_error : float, optional
        The largest vertex error over every vertex of every frame, in mesh units; default
        :data:`GLB_MAX_ERROR_M` / ``meters_per_unit`` (1 mm); ``math.inf`` turns it off.
    meters_per_unit : float
        The mesh's unit in metres (0.01 for centimetres), for the default ``max_error``.

    Returns
    -------
    MorphBasis
        ``frames ≈ mesh.vertices + weights @ targets``.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export.gltf import morph_basis
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> frames = mesh.vertices + np.linspace(0, 1, 5)[:, None, None] * [0, 0, 1]
    >>> basis = morph_basis(mesh, frames)
    >>> basis.names, basis.weights.shape
    (('offset', 'motion_01'), (5, 2))
    >>> bool(np.allclose(mesh.vertices + np.tensordot(basis.weights, basis.targets, axes=1), frames))
    True
    """
    mesh = as_mesh(mesh, name="mesh")
    frames = _checked_frames(mesh, frames)
    cap = positive_int(max_targets, "max_targets")
    modes = None if targets is None else non_negative_int(targets, "targets")
    if modes is not None and modes + 1 > cap:
        raise FaceDriveError(f"targets: {modes} modes plus the offset exceed max_targets={cap}")
    scale = None if error_scale is None else positive_number(error_scale, "error_scale")
    if max_error is None:
        max_error = GLB_MAX_ERROR_M / positive_number(meters_per_unit, "meters_per_unit")
    bound = positive_number(max_error, "max_error", allow_inf=True)
    bound = None if np.isinf(bound) else bound
    offset, weights, modes_k = _target_basis(mesh.vertices, frames, modes, scale, bound, cap - 1, _storage)
    all_targets = np.concatenate([offset[None], modes_k])
    all_weights = np.concatenate([np.ones((len(frames), 1)), weights], axis=1)
    names = (_OFFSET_TARGET, *(f"motion_{k:02d}" for k in range(1, len(all_targets))))
    chosen = modes is None
    return MorphBasis(all_targets, all_weights, names, scale if chosen else None, bound if chosen else None)


# ----------------------------------------------------------------------------- GLB reading

_NUMPY_TYPE = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NORMALIZER = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


def _view_data(document: dict, binary: bytes, view: dict) -> tuple[bytes, int]:
    """A buffer view's bytes and the offset of the view in them (meshopt views decoded)."""
    packed = view.get("extensions", {}).get(_MESHOPT)
    if packed is None:
        return binary, view.get("byteOffset", 0)
    try:
        import meshopt
    except ImportError:
        raise FaceDriveError("the file is EXT_meshopt_compression-compressed: pip install meshopt to read it") from None
    start = packed.get("byteOffset", 0)
    data = meshopt.decode_gltf_buffer(binary[start : start + packed["byteLength"]], packed["count"],
                                      packed["byteStride"], packed["mode"], packed.get("filter"))
    return np.ascontiguousarray(data).tobytes(), 0


def _read_accessor(document: dict, binary: bytes, index: int) -> np.ndarray:
    """An accessor's values as a (count, width) float64 array (strided, normalized allowed)."""
    accessor = document["accessors"][index]
    view = document["bufferViews"][accessor["bufferView"]]
    dtype = np.dtype(_NUMPY_TYPE[accessor["componentType"]])
    width, count = _WIDTH[accessor["type"]], accessor["count"]
    row_bytes = dtype.itemsize * width
    stride = view.get("byteStride", row_bytes)
    if not (isinstance(count, int) and count >= 1 and isinstance(stride, int) and stride >= row_bytes):
        # a stride shorter than an element would let a few bytes claim any number of rows
        raise ValueError(f"accessor {index}: count {count!r} and byteStride {stride!r} (an element is {row_bytes} bytes)")
    data, start = _view_data(document, binary, view)
    offset = start + accessor.get("byteOffset", 0)
    raw = np.frombuffer(data, dtype=np.uint8, count=stride * (count - 1) + row_bytes, offset=offset)
    rows = np.lib.stride_tricks.as_strided(raw, (count, row_bytes), (stride, 1))
    values = np.ascontiguousarray(rows).view(dtype).reshape(count, width).astype(np.float64)
    if accessor.get("normalized"):
        values = np.maximum(values / _NORMALIZER[accessor["componentType"]], -1.0)
    return values


def read_glb(path) -> GlbAnimation:
    """Read the morph-target animation of a GLB file's first mesh.

    Reads what :func:`write_glb` writes (quantized or not), and any GLB whose first mesh's
    first triangle primitive has morph targets animated by a ``weights`` channel (the first
    such animation; an unanimated mesh gives its default weights as one frame). Positions
    come back in the mesh's units: the node's translation and scale are applied, then
    divided by ``extras.facedrive.metersPerUnit`` where the file has it.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    GlbAnimation
        Base positions, triangles, targets and the weights at the key frames;
        ``.frames`` rebuilds the vertex positions, ``.file_frames`` in file order.

    Raises
    ------
    FaceDriveError
        If the file is missing or not a GLB file of that kind.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export import read_glb, write_glb
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> _ = write_glb("/tmp/rise.glb", mesh, mesh.vertices + np.zeros((5, 1, 3)) + [[[0, 0, 0.1]]], 25.0)
    >>> read_glb("/tmp/rise.glb").frames.shape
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
        document = load_json(path, text=data[20 : 20 + json_length])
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
        uv = None
        if "TEXCOORD_0" in primitive["attributes"]:
            uv = _read_accessor(document, binary, primitive["attributes"]["TEXCOORD_0"])
        extras = mesh_doc.get("extras", {})
        default_names = [f"target_{k}" for k in range(len(targets))]
        names = tuple(extras.get("targetNames", default_names))
        ours = extras.get("facedrive", {})
        n_file = int(ours.get("fileVertices", len(positions)))
        seams = np.asarray(ours.get("seamVertices", []), dtype=np.int64)
        mesh_nodes = [i for i, node in enumerate(document.get("nodes", [])) if node.get("mesh") == 0]
        node = document["nodes"][mesh_nodes[0]] if mesh_nodes else {}
        # undo the node's translation and uniform scale (quantization), back to mesh units
        units = float(ours.get("metersPerUnit", 1.0))
        scale = np.asarray(node.get("scale", [1.0, 1.0, 1.0])) / units
        translation = np.asarray(node.get("translation", [0.0, 0.0, 0.0])) / units
        positions = positions * scale + translation
        targets = targets * scale
        times = np.zeros(1)
        weights = np.asarray([mesh_doc.get("weights", [0.0] * len(targets))], dtype=np.float64)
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
    except FaceDriveError:
        raise
    except (KeyError, IndexError, ValueError, struct.error, TypeError) as exc:
        raise FaceDriveError(
            f"{path}: not a GLB file with a morph-target mesh ({exc.__class__.__name__}: {exc})"
        ) from None
    return GlbAnimation(positions, triangles, targets, names, times, weights, uv, n_file, seams)
