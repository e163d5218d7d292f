"""What an input file may ask of us: the read budget, and the one safe way to load NumPy and JSON files.

A file states sizes (an ``.npy`` header's shape, a ZIP member's uncompressed size, a frame
number, a polygon's corner count, a JSON document's nesting) that the reader would
otherwise believe and allocate. Every reader checks what a file claims against the
file's real size and against :func:`read_budget_bytes` *before* allocating, and refuses
it with a :class:`~facedrive.errors.FaceDriveError` naming the file.

The budget: one input file may make facedrive allocate at most ``FACEDRIVE_READ_BUDGET_MB``
MiB (default 2048) for the arrays it decodes. JSON: at most :data:`MAX_JSON_DEPTH` levels
of nesting and :data:`MAX_JSON_INTEGER_DIGITS` digits in an integer. NumPy files: never a
pickle (object arrays are refused), and an ``.npy`` header, or an NPZ member's, must
describe no more bytes than the file (member) holds.
"""

from __future__ import annotations

import json
import math
import os
import re
import zipfile
import zlib
from pathlib import Path

import numpy as np

from .errors import FaceDriveError

__all__ = [
    "READ_BUDGET_ENV",
    "MAX_JSON_DEPTH",
    "MAX_JSON_INTEGER_DIGITS",
    "read_budget_bytes",
    "check_allocation",
    "load_npy",
    "load_npz",
    "load_json",
]

#: Environment variable that sets the read budget in MiB.
READ_BUDGET_ENV = "FACEDRIVE_READ_BUDGET_MB"
_DEFAULT_BUDGET_MB = 2048

#: Deepest nesting of arrays and objects a JSON input may have (maps, manifests and glTF need under 10).
MAX_JSON_DEPTH = 64

#: Most digits an integer in a JSON input may have (Python refuses over 4300 with a raw ValueError).
MAX_JSON_INTEGER_DIGITS = 64


def read_budget_bytes() -> int:
    """Bytes one input file may make facedrive allocate: ``FACEDRIVE_READ_BUDGET_MB`` MiB, default 2048.

    Examples
    --------
    >>> read_budget_bytes() >= 2**20
    True
    """
    text = os.environ.get(READ_BUDGET_ENV, "").strip()
    if not text:
        return _DEFAULT_BUDGET_MB * 2**20
    try:
        megabytes = float(text)
    except ValueError:
        megabytes = math.nan
    if not (math.isfinite(megabytes) and megabytes > 0):
        raise FaceDriveError(f"{READ_BUDGET_ENV}: expected a positive number of MiB, got {text!r}")
    return int(megabytes * 2**20)


def _mib(n_bytes: float) -> str:
    return f"{n_bytes / 2**20:,.0f} MiB" if n_bytes >= 2**20 else f"{n_bytes:,.0f} bytes"


def check_allocation(n_bytes: float, where: str, what: str) -> None:
    """Refuse, naming ``where``, an input whose ``what`` would need more than the read budget.

    Parameters
    ----------
    n_bytes : float
        What the allocation would take (a float, so that a lying count cannot overflow).
    where : str
        The file, as the message should name it.
    what : str
        What would be allocated, e.g. ``"a take of 2000000001 frames x 3 markers"``.

    Examples
    --------
    >>> check_allocation(8 * 10**6, "take.csv", "a take of 10**6 frames")
    >>> check_allocation(8e12, "take.csv", "a take of 10**12 frames")
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: take.csv: a take of 10**12 frames would need 7,629,395 MiB, more than ...
    """
    budget = read_budget_bytes()
    if not n_bytes <= budget:  # also refuses NaN
        raise FaceDriveError(
            f"{where}: {what} would need {_mib(n_bytes)}, more than the {_mib(budget)} read budget "
            f"(set {READ_BUDGET_ENV} to allow more)"
        )


# ----------------------------------------------------------------------------- NumPy files


def _array_header(handle, where: str) -> tuple[tuple[int, ...], np.dtype, bool, int]:
    """Shape, dtype, order and byte length of the ``.npy`` header at the handle's position."""
    start = handle.tell()
    try:
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(handle, max_header_size=10_000)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(handle, max_header_size=10_000)
        else:
            raise ValueError(f"unknown .npy version {version}")
    except (ValueError, SyntaxError, EOFError, OSError) as exc:
        raise FaceDriveError(f"{where}: not a readable NumPy array ({_first_line(exc)})") from None
    if dtype.hasobject:
        raise FaceDriveError(
            f"{where}: holds Python objects (dtype {dtype}), which only a pickle can load; facedrive never loads "
            "pickles: save plain numeric or string arrays"
        )
    return tuple(int(n) for n in shape), dtype, fortran, handle.tell() - start


_READ_SLICE = 1 << 22


def _checked_array(handle, where: str, available: int) -> np.ndarray:
    """Read one ``.npy`` array after checking its header against ``available`` bytes and the budget."""
    shape, dtype, fortran, header_bytes = _array_header(handle, where)
    claimed = float(math.prod(shape)) * dtype.itemsize
    if claimed > available - header_bytes:
        raise FaceDriveError(
            f"{where}: the array header claims shape {shape} of {dtype} ({_mib(claimed)}) but the file holds "
            f"{_mib(max(available - header_bytes, 0))} of data"
        )
    check_allocation(claimed, where, f"an array of shape {shape}")
    count = math.prod(shape)
    data = bytearray(int(claimed))  # writable, so the array needs no copy
    view, got = memoryview(data), 0
    while got < len(data):  # in slices: a ZIP member's readinto inflates a whole request into a temporary first
        step = handle.readinto(view[got:got + _READ_SLICE])
        if not step:
            break
        got += step
    if got != len(data):
        raise FaceDriveError(f"{where}: the array data is cut short ({got} of {len(data)} bytes)")
    array = np.frombuffer(data, dtype=dtype, count=count)
    if fortran:
        return array.reshape(shape[::-1]).transpose()
    return array.reshape(shape)


def load_npy(path, where: str | None = None) -> np.ndarray:
    """Read an ``.npy`` file safely: no pickle, a header no larger than the file, within the read budget.

    Parameters
    ----------
    path : str or Path
    where : str, optional
        How messages name the file (default: the path).

    Returns
    -------
    ndarray
        A writable array of the shape and dtype the header states.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from pathlib import Path
    >>> path = Path(tempfile.mkdtemp()) / "a.npy"
    >>> np.save(path, np.arange(3.0))
    >>> load_npy(path)
    array([0., 1., 2.])
    """
    path = Path(path)
    where = str(path) if where is None else where
    try:
        with open(path, "rb") as handle:
            return _checked_array(handle, where, os.fstat(handle.fileno()).st_size)
    except OSError as exc:
        raise FaceDriveError(f"{where}: cannot read ({_first_line(exc)})") from None


def load_npz(path, where: str | None = None) -> dict[str, np.ndarray]:
    """Read every array of an ``.npz`` archive safely, checking each member before it is inflated.

    Each member's stated uncompressed size bounds what ``zipfile`` will inflate; its
    ``.npy`` header must describe no more than that, no object dtype (pickle), and all
    members together must fit the read budget -- so a small archive that would inflate
    to gigabytes (a ZIP bomb) is refused before any of it is inflated.

    Parameters
    ----------
    path : str or Path
    where : str, optional
        How messages name the file (default: the path).

    Returns
    -------
    dict
        Member name (without ``.npy``) -> array.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from pathlib import Path
    >>> path = Path(tempfile.mkdtemp()) / "a.npz"
    >>> np.savez_compressed(path, positions=np.zeros((2, 1, 3)))
    >>> load_npz(path)["positions"].shape
    (2, 1, 3)
    """
    path = Path(path)
    where = str(path) if where is None else where
    try:
        with zipfile.ZipFile(path) as archive:
            members = [info for info in archive.infolist() if not info.is_dir()]
            stated = float(sum(info.file_size for info in members))
            check_allocation(stated, where, f"{len(members)} arrays inflating to {_mib(stated)}")
            arrays = {}
            for info in members:
                name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                with archive.open(info) as member:
                    arrays[name] = _checked_array(member, f"{where}: array '{name}'", info.file_size)
            return arrays
    except FaceDriveError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, OSError, ValueError,
            NotImplementedError) as exc:
        raise FaceDriveError(f"{where}: not a readable NPZ file ({_first_line(exc)})") from None


# ----------------------------------------------------------------------------- JSON

# a JSON string (quotes and escapes), so that brackets inside strings are not counted as nesting
_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.S)


def _nesting_depth(data: bytes) -> int:
    """Deepest bracket nesting of a JSON text, counted without recursion (strings removed first)."""
    bare = np.frombuffer(_JSON_STRING.sub(b'""', data), dtype=np.uint8)
    step = np.isin(bare, (ord("["), ord("{"))).astype(np.int64) - np.isin(bare, (ord("]"), ord("}")))
    return int(np.cumsum(step).max()) if step.size else 0


class _HugeInteger(Exception):
    pass


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_JSON_INTEGER_DIGITS:
        raise _HugeInteger(len(text.lstrip("-")))
    return int(text)


def load_json(source, where: str | None = None, *, text: str | bytes | None = None, object_pairs_hook=None):
    """Parse a JSON input safely: depth and integer size checked, every failure a one-line error naming it.

    Parameters
    ----------
    source : str or Path
        The file to read, or (with ``text``) just the name to put in messages.
    where : str, optional
        How messages name the input (default: ``source``).
    text : str or bytes, optional
        JSON already read (a GLB's JSON chunk, a raw cache's header line).
    object_pairs_hook : callable, optional
        Passed to :func:`json.loads` (for example to refuse duplicate keys).

    Returns
    -------
    object
        The parsed document.

    Examples
    --------
    >>> load_json("map.json", text='{"a": [1, 2]}')
    {'a': [1, 2]}
    >>> load_json("map.json", text="[" * 100 + "]" * 100)
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: map.json: JSON nested 100 levels deep, more than the 64 facedrive reads
    """
    where = str(source) if where is None else where
    if text is None:
        try:
            data = Path(source).read_bytes()
        except OSError as exc:
            raise FaceDriveError(f"{where}: cannot read ({_first_line(exc)})") from None
    else:
        data = text.encode("utf-8", errors="surrogatepass") if isinstance(text, str) else bytes(text)
    try:
        decoded = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise FaceDriveError(f"{where}: not UTF-8 text") from None
    depth = _nesting_depth(data)
    if depth > MAX_JSON_DEPTH:
        raise FaceDriveError(f"{where}: JSON nested {depth} levels deep, more than the {MAX_JSON_DEPTH} facedrive reads")
    try:
        return json.loads(decoded, parse_int=_bounded_int, object_pairs_hook=object_pairs_hook)
    except _HugeInteger as huge:
        raise FaceDriveError(
            f"{where}: an integer of {huge.args[0]} digits (at most {MAX_JSON_INTEGER_DIGITS} are read)"
        ) from None
    except json.JSONDecodeError as exc:
        raise FaceDriveError(f"{where}: not valid JSON ({exc})") from None
    except RecursionError:  # the depth check above keeps this away; a last line of defence
        raise FaceDriveError(f"{where}: JSON nested too deeply") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
