"""Reading untrusted C3D files without letting a crash or a huge allocation take us down.

``ezc3d`` is a C++ library: on a corrupt file it can segfault (one changed byte was enough
in a sweep of 400 mutated files), throw ``std::bad_alloc`` or ask for gigabytes because a
header field says so. Two layers keep that away from the caller:

1. :func:`check_structure` walks the header and the parameter section in pure Python and
   refuses a file whose sizes, offsets or parameter records do not fit inside it, before
   any byte reaches ``ezc3d``;
2. :func:`parse` runs ``ezc3d`` in a child process (one kept alive and reused, so a take of
   many files pays the start-up once) under an address-space limit (``RLIMIT_AS``) and a
   time limit. A signal, ``bad_alloc``, a hang or any exception in the child becomes a
   :class:`~facedrive.errors.FaceDriveError` naming the file; the child is replaced.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

if __name__ != "__main__":  # the child runs this file as a script and needs nothing else of facedrive
    from ..errors import FaceDriveError

#: Memory the child may use beyond what it holds after start-up: this floor, or this many
#: times the file size, whichever is larger (ezc3d keeps every sample as an object, about
#: ten times its size on disk).
MEMORY_FLOOR = 768 * 2**20
MEMORY_PER_FILE_BYTE = 40

#: Seconds a parse may take: this floor plus this many per MB of file.
TIME_FLOOR_S = 60.0
TIME_PER_MB_S = 5.0

_BLOCK = 512
_PROCESSORS = {84: "<", 85: "<", 86: ">"}  # Intel, DEC (little-endian words), MIPS (big-endian)
_POINT_KEYS = ("LABELS", "RATE", "UNITS", "Y_SCREEN")


def _unreadable(path: Path, why: str) -> FaceDriveError:
    return FaceDriveError(f"{path}: not a readable C3D file ({why})")


# ----------------------------------------------------------------------------- structure


def check_structure(path: Path) -> dict:
    """Refuse a C3D file whose header or parameter section does not fit inside it.

    Checks the signature, the processor type, that the parameter section and the data
    start lie within the file, and that every group and parameter record (name, offset,
    type, dimensions, data, description) lies within the parameter section and points
    forward. Reads only the header and the parameter section.

    Returns
    -------
    dict
        ``point_frames``: the POINT:FRAMES parameter as written in the file (None if absent).
        (ezc3d reports it rewritten to what it managed to read, so it cannot tell a cut file.)
        ``long_frames`` (POINT:LONG_FRAMES, a float) and ``trial_frames``
        (TRIAL:ACTUAL_END_FIELD - ACTUAL_START_FIELD + 1, each two 16-bit words): the frame
        count of a take too long for the 16-bit header and POINT:FRAMES (None if absent).

    Raises
    ------
    FaceDriveError
        ``FILE: not a readable C3D file (...)`` naming the first inconsistency.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from facedrive.motion._c3d_sandbox import check_structure
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "bad.c3d"
    >>> _ = path.write_bytes(bytes([2, 0x50]) + bytes(510))  # a header whose parameter block is missing
    >>> check_structure(path)
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: ...: not a readable C3D file (the parameter section starts at block 2, ...)
    """
    size = path.stat().st_size
    with open(path, "rb") as handle:
        header = handle.read(_BLOCK)
        if len(header) < _BLOCK:
            raise _unreadable(path, f"{size} bytes, shorter than the 512-byte header")
        if header[1] != 0x50:
            raise _unreadable(path, "no C3D signature (0x50) in the header")
        first_block = header[0]
        start = (first_block - 1) * _BLOCK
        if first_block < 2 or start + 4 > size:
            raise _unreadable(path, f"the parameter section starts at block {first_block}, outside the file")
        handle.seek(start)
        head = handle.read(4)
        n_blocks, processor = head[2], head[3]
        if processor not in _PROCESSORS:
            raise _unreadable(path, f"unknown processor type {processor} in the parameter section")
        end = start + n_blocks * _BLOCK
        if n_blocks == 0 or end > size:
            raise _unreadable(path, f"the parameter section claims {n_blocks} blocks, past the end of the file")
        handle.seek(start)
        section = handle.read(n_blocks * _BLOCK)
    order = _PROCESSORS[processor]
    data_start = struct.unpack(f"{order}H", header[16:18])[0]
    if data_start < first_block + n_blocks or (data_start - 1) * _BLOCK > size:
        raise _unreadable(path, f"the data start block {data_start} is inside the parameters or past the end")
    groups, parameters = _check_records(path, section, order)

    def parameter(group: str, name: str):
        ids = [gid for gid, title in groups.items() if title == group]
        return parameters.get((ids[0], name)) if ids else None

    start = _field(parameter("TRIAL", "ACTUAL_START_FIELD"), order)
    end = _field(parameter("TRIAL", "ACTUAL_END_FIELD"), order)
    return {"point_frames": _decoded(parameter("POINT", "FRAMES"), order, processor),
            "long_frames": _decoded(parameter("POINT", "LONG_FRAMES"), order, processor),
            "trial_frames": end - start + 1 if start is not None and end is not None else None}


def _field(parameter, order: str) -> int | None:
    """A TRIAL:ACTUAL_*_FIELD value: two 16-bit words, low word first (how Vicon writes frame numbers past 65535)."""
    if parameter is None:
        return None
    kind, data = parameter
    if kind != 2 or len(data) < 4:
        return None
    low, high = struct.unpack(f"{order}HH", data[:4])
    return low + 65536 * high


def _decoded(parameter, order: str, processor: int) -> float | None:
    if parameter is None:
        return None
    kind, data = parameter
    if kind == 2 and len(data) >= 2:
        return float(struct.unpack(f"{order}H", data[:2])[0])  # frame counts are unsigned in practice
    if kind == 4 and len(data) >= 4 and processor != 85:  # DEC (VAX) floats are not IEEE: skip
        return float(struct.unpack(f"{order}f", data[:4])[0])
    return None


def _check_records(path: Path, section: bytes, order: str) -> tuple[dict, dict]:
    # a loop over parameter records (tens to hundreds), never over samples
    end = len(section)
    pos = 4
    groups: dict[int, str] = {}
    parameters: dict[tuple[int, str], tuple[int, bytes]] = {}
    while pos + 2 <= end:
        n_chars = abs(struct.unpack("b", section[pos:pos + 1])[0])
        if n_chars == 0:
            return groups, parameters  # the end of the parameters
        record_id = struct.unpack("b", section[pos + 1:pos + 2])[0]
        name = section[pos + 2:pos + 2 + n_chars].decode("ascii", errors="replace").strip().upper()
        offset_at = pos + 2 + n_chars
        if record_id == 0 or offset_at + 2 > end:
            raise _unreadable(path, f"parameter record at byte {pos} runs past the parameter section")
        offset = struct.unpack(f"{order}h", section[offset_at:offset_at + 2])[0]
        body = offset_at + 2
        if record_id > 0:  # a parameter: type, dimensions, data
            if body + 2 > end:
                raise _unreadable(path, f"parameter record at byte {pos} runs past the parameter section")
            kind = struct.unpack("b", section[body:body + 1])[0]
            n_dims = section[body + 1]
            if kind not in (-1, 1, 2, 4) or n_dims > 7:
                raise _unreadable(path, f"parameter record at byte {pos} has type {kind} and {n_dims} dimensions")
            dims = section[body + 2:body + 2 + n_dims]
            count = int(np.prod(list(dims))) if n_dims else 1
            data_at = body + 2 + n_dims
            body = data_at + abs(kind) * count
            parameters[(record_id, name)] = (kind, section[data_at:min(body, end)])
        else:
            groups[-record_id] = name
        if body + 1 > end or body + 1 + section[body] > end:
            raise _unreadable(path, f"parameter record at byte {pos} runs past the parameter section")
        if offset == 0:
            return groups, parameters  # the last record
        following = offset_at + offset
        if offset < 0 or following <= pos or following > end:
            raise _unreadable(path, f"parameter record at byte {pos} points to byte {following}")
        pos = following
    return groups, parameters


# ----------------------------------------------------------------------------- child process


def parse(path: Path, long_frames: int | None = None) -> dict:
    """Parse a C3D file with ezc3d in the sandbox child; see the module docstring.

    Parameters
    ----------
    path : Path
    long_frames : int, optional
        The frame count of a take longer than 65,535 frames (from POINT:LONG_FRAMES or the
        TRIAL fields). ezc3d reads only as many frames as its 16-bit frame fields hold, so
        the child then reads the point samples of all ``long_frames`` frames itself, from
        the data section laid out as the header describes (Intel files only).

    Returns
    -------
    dict
        ``points`` (4, m, F) float64, ``residuals`` (1, m, F) or empty, and ``point``, the
        values of the POINT parameters LABELS*, RATE, UNITS*, Y_SCREEN (lists).

    Examples
    --------
    >>> from importlib.resources import files
    >>> from facedrive.motion._c3d_sandbox import parse
    >>> parsed = parse(files("facedrive") / "data" / "takes" / "synthetic_talk_10s.c3d")
    >>> parsed["points"].shape, parsed["point"]["RATE"]
    ((4, 100, 300), [30.0])
    """
    size = path.stat().st_size
    limit = max(MEMORY_FLOOR, MEMORY_PER_FILE_BYTE * size)
    timeout = TIME_FLOOR_S + TIME_PER_MB_S * size / 1e6
    with _LOCK:
        worker = _worker()
        try:
            # absolute: the child is kept between files and keeps the working folder it started in
            reply = worker.ask((os.path.abspath(path), limit, long_frames), timeout)
        except _ChildDied as died:
            _retire()
            raise _unreadable(path, f"{died}; memory limit {limit / 2**20:.0f} MiB") from None
    status, payload = reply
    if status != "ok":
        if payload.startswith("MemoryError"):
            _retire()  # a child that ran out of memory may be in a bad state: start afresh next time
        raise _unreadable(path, payload)
    return payload


def prestart() -> None:
    """Start the sandbox child now, so that its start-up overlaps other work (loading the mesh)."""
    with _LOCK:
        _worker()


class _ChildDied(Exception):
    pass


class _Worker:
    def __init__(self) -> None:
        env = dict(os.environ)
        # one thread: RLIMIT_AS counts address space, and each BLAS thread reserves some
        env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
        # this file as a script: the child imports only numpy and ezc3d, not facedrive (a
        # fraction of the start-up); -P keeps this folder (which holds io.py) off sys.path
        self.process = subprocess.Popen(
            [sys.executable, "-P", __file__], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, env=env, close_fds=True,
        )
        self.owner = os.getpid()

    def alive(self) -> bool:
        return self.owner == os.getpid() and self.process.poll() is None

    def ask(self, request, timeout: float):
        try:
            _send(self.process.stdin, request)
            return _receive(self.process.stdout, timeout)
        except TimeoutError:  # before OSError, its base class
            self.process.kill()
            self.process.wait()
            raise _ChildDied(f"parsing took longer than {timeout:.0f} s") from None
        except (BrokenPipeError, EOFError, OSError, pickle.UnpicklingError, struct.error):
            raise _ChildDied(self._death()) from None

    def _death(self) -> str:
        try:
            code = self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.process.kill()
            code = self.process.wait()
        if code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            return f"the C3D parser crashed with {name}"
        return f"the C3D parser exited with status {code}"

    def stop(self) -> None:
        if self.process.poll() is None:
            try:
                self.process.stdin.close()
                self.process.wait(timeout=2)
            except (OSError, subprocess.TimeoutExpired):
                self.process.kill()
                self.process.wait()


_LOCK = threading.Lock()
_CURRENT: list[_Worker] = []


def _worker() -> _Worker:
    if _CURRENT and _CURRENT[0].alive():
        return _CURRENT[0]
    _retire()
    _CURRENT.append(_Worker())
    return _CURRENT[0]


def _retire() -> None:
    while _CURRENT:
        worker = _CURRENT.pop()
        if worker.owner == os.getpid():
            worker.stop()


atexit.register(_retire)


def _send(stream, message) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(struct.pack("<Q", len(data)) + data)
    stream.flush()


def _receive(stream, timeout: float | None):
    deadline = None if timeout is None else time.monotonic() + timeout
    size = struct.unpack("<Q", _read_exact(stream, 8, deadline))[0]
    return pickle.loads(_read_exact(stream, size, deadline))


def _read_exact(stream, count: int, deadline: float | None) -> bytes:
    fd = stream.fileno()
    chunks, missing = [], count
    while missing:
        if deadline is not None:
            ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                raise TimeoutError
        chunk = os.read(fd, min(missing, 1 << 20))
        if not chunk:
            raise EOFError
        chunks.append(chunk)
        missing -= len(chunk)
    return b"".join(chunks)


def _serve() -> None:
    """The child's loop: one request (path, memory limit, long frame count) in, one reply out, until EOF."""
    # keep the protocol stream to ourselves: anything the C++ library prints goes to stderr
    protocol_out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    requests = sys.stdin.buffer
    while True:
        try:
            path, limit, long_frames = _receive(requests, None)
        except EOFError:
            return
        _limit_memory(limit)
        try:
            reply = ("ok", _parse_here(path, long_frames))
        except BaseException as exc:  # noqa: BLE001 - everything goes back to the parent as text
            text = str(exc).strip().splitlines()
            reply = ("error", f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__)
        try:
            _send(protocol_out, reply)
        except MemoryError:
            _send(protocol_out, ("error", "MemoryError: the take does not fit in the memory limit"))


def _limit_memory(extra: int) -> None:
    try:
        import resource
    except ImportError:  # not POSIX: only the process isolation remains
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    wanted = _address_space() + extra
    if hard != resource.RLIM_INFINITY:
        wanted = min(wanted, hard)
    with contextlib.suppress(ValueError, OSError):  # a limit the system refuses: isolation remains
        resource.setrlimit(resource.RLIMIT_AS, (wanted, hard))


def _address_space() -> int:
    try:
        with open("/proc/self/statm") as statm:
            return int(statm.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return 512 * 2**20


def _parse_here(path: str, long_frames: int | None = None) -> dict:
    import ezc3d

    c3d = ezc3d.c3d(path)
    points = np.asarray(c3d["data"]["points"], dtype=np.float64)
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"]) if "meta_points" in c3d["data"] else np.empty(0)
    if long_frames is not None and long_frames > points.shape[-1]:
        points, residuals = _long_points(path, points.shape[1], long_frames)
    params = c3d["parameters"]["POINT"]
    point = {}
    for key in params:
        if key.rstrip("0123456789") in _POINT_KEYS:
            values = np.asarray(params[key]["value"]).ravel()
            point[key] = [v.item() if isinstance(v, np.generic) else v for v in values]
    return {"points": points, "residuals": residuals, "point": point}


def _long_points(path: str, n_points: int, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Points (4, m, F) and residuals (1, m, F) of all ``n_frames`` frames, read from the data section.

    Each frame holds, per point, x, y, z and a fourth word (camera mask in the low 16 bits,
    residual in the high ones; a negative residual marks a missing sample), then the frame's
    analog samples; float storage (a negative header scale) uses 4-byte words, integer
    storage 2-byte words times the scale (a byte each of mask and residual). This is how
    ezc3d reads a frame; it is needed only past the 65,535 frames ezc3d's 16-bit frame
    count lets it read.
    """
    with open(path, "rb") as handle:
        header = handle.read(_BLOCK)
        handle.seek((header[0] - 1) * _BLOCK + 3)
        processor = handle.read(1)[0]
        if processor != 84:
            raise ValueError(f"a take of {n_frames} frames (over 65535) is read only from Intel-format files, "
                             f"this one has processor type {processor}")
        stated_points, analog_per_frame = struct.unpack("<HH", header[2:6])
        scale = struct.unpack("<f", header[12:16])[0]
        data_start = struct.unpack("<H", header[16:18])[0]
        if stated_points != n_points:
            raise ValueError(f"the header states {stated_points} points, the parameters {n_points}")
        words = 4 * n_points + analog_per_frame
        handle.seek((data_start - 1) * _BLOCK)
        dtype = np.dtype("<f4") if scale < 0 else np.dtype("<i2")
        block = np.fromfile(handle, dtype=dtype, count=n_frames * words)
    if block.size != n_frames * words:
        raise ValueError(f"the data section holds {block.size // max(words, 1)} of {n_frames} frames")
    samples = block.reshape(n_frames, words)[:, :4 * n_points].reshape(n_frames, n_points, 4)
    halves = np.ascontiguousarray(samples[..., 3]).view("<i2" if scale < 0 else np.int8)
    fourth = halves.reshape(n_frames, n_points, 2)[..., 1]  # the high word (float) or byte (integer storage)
    xyz = samples[..., :3].astype(np.float64) * (1.0 if scale < 0 else np.float64(scale))
    residuals = (fourth.T * abs(np.float64(scale)))[None]  # (1, m, F)
    points = np.ones((4, n_points, n_frames))
    points[:3] = xyz.transpose(2, 1, 0)
    points[:3, residuals[0] < 0] = np.nan
    return points, residuals


if __name__ == "__main__":
    _serve()
