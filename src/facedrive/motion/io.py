"""Motion-capture takes in and out: C3D, TRC, CSV and NumPy files.

A :class:`Take` is a sequence of marker positions, ``positions[f, j]`` the 3D position of
marker ``j`` in frame ``f``, with NaN where the marker was not seen (occluded, dropped).
It carries what the numbers mean: the marker names, the frame rate, the length unit and
which axis points up, because a face driver fed millimetres as centimetres or a Z-up lab
frame as Y-up produces nonsense without any error.

Formats
-------
C3D
    The biomechanics standard, read and written with ``ezc3d``: ``POINT:LABELS`` (and
    ``LABELS2``, ... past 255 markers), ``POINT:RATE``, ``POINT:UNITS``; a negative residual
    marks an invalid (occluded) sample. ``POINT:Y_SCREEN`` ("+Y" or "+Z"), where present,
    gives the up axis.
TRC
    The Motion Analysis / OpenSim tab-separated text format: a ``PathFileType`` line, a line
    of keys (``DataRate ... NumFrames NumMarkers Units ...``) and their values, the marker
    names (``Frame#  Time  name1 . . name2 ...``), the ``X1 Y1 Z1 ...`` line, then one row
    per frame; an empty cell is a missing sample.
CSV
    Long: columns ``frame, marker, x, y, z`` (and optionally ``time``), one row per frame
    and marker. Wide: one row per frame, columns ``<name>_x, <name>_y, <name>_z`` (or
    ``<name>:X``, ``<name>.x``), optionally ``frame`` and ``time``. A ``time`` column gives
    the frame rate; CSV states no units, so ``units=`` is required.
NPY / NPZ
    A bare (F, m, 3) array (``frame_rate=`` and ``units=`` required), or an archive with keys
    ``positions`` and optionally ``marker_names``, ``frame_rate``, ``units``, ``up_axis``.

The ``units``, ``up_axis`` and ``frame_rate`` options of :func:`read_take` *declare* what
the numbers in the file are (overriding what the file states, or filling in what it does
not); to convert, use :meth:`Take.to_units` and :meth:`Take.to_up_axis`.
"""

from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError, one_of, positive_number, quoted_list
from ..files import atomic_write
from ..limits import check_allocation, load_npy, load_npz

__all__ = [
    "Take",
    "read_take",
    "write_take",
    "write_c3d",
    "write_trc",
    "write_csv",
    "TAKE_SUFFIXES",
    "CSV_LAYOUTS",
    "UNITS",
]

#: File suffixes :func:`read_take` understands (:func:`write_take` writes all but ``.npy``).
TAKE_SUFFIXES = (".c3d", ".trc", ".csv", ".npy", ".npz")

#: Row layouts :func:`write_csv` writes (and :func:`read_take` reads).
CSV_LAYOUTS = ("wide", "long")

#: Length units a take may be in, and their size in metres.
UNITS: dict[str, float] = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}

_UNIT_ALIASES = {
    "mm": "mm", "millimeter": "mm", "millimeters": "mm", "millimetre": "mm", "millimetres": "mm",
    "cm": "cm", "centimeter": "cm", "centimeters": "cm", "centimetre": "cm", "centimetres": "cm",
    "m": "m", "meter": "m", "meters": "m", "metre": "m", "metres": "m",
}

# Z-up (x right, y forward, z up) to Y-up (x right, y up, z toward the viewer): a proper
# rotation of -90 degrees about x, (x, y, z) -> (x, z, -y).
_Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _normalised_units(units, where: str) -> str:
    key = str(units).strip().lower()
    if key not in _UNIT_ALIASES:
        raise FaceDriveError(f"{where}: unknown length unit '{units}' (expected mm, cm or m)")
    return _UNIT_ALIASES[key]


def _normalised_up_axis(axis, where: str) -> str:
    key = str(axis).strip().lower().lstrip("+-")
    one_of(key, ("y", "z"), f"{where}: up axis")
    return key


def _normalised_rate(rate, where: str) -> float:
    return positive_number(rate, f"{where}: frame rate")


def _check_key_times(rate: float, n_frames: int, where: str) -> None:
    """Refuse a rate whose frame times collapse or overflow as float32 (how glTF stores key times)."""
    with np.errstate(over="ignore"):
        times = (np.arange(n_frames) / rate).astype(np.float32)
    if not (np.isfinite(times[-1]) and (np.diff(times) > 0).all()):
        raise FaceDriveError(
            f"{where}: frame rate {rate:g} gives {n_frames} frame times that do not increase in float32 "
            "(the precision of animation key times); give the frame rate in frames per second"
        )


@dataclass
class Take:
    """A motion-capture take: marker positions per frame, with their meaning.

    Parameters
    ----------
    positions : (F, m, 3) float64 array
        ``positions[f, j]`` is marker ``j`` in frame ``f``; NaN where it is missing.
    marker_names : list of str, length m
        Unique marker names.
    frame_rate : float
        Frames per second.
    units : {'mm', 'cm', 'm'}
        Length unit of ``positions``.
    up_axis : {'y', 'z'}
        Which axis points up in the capture frame.
    source : str
        Where the take came from, used in error messages.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.motion import Take
    >>> take = Take(np.zeros((4, 2, 3)), ["a", "b"], frame_rate=100.0, units="mm")
    >>> take.n_frames, take.n_markers, take.duration
    (4, 2, 0.04)
    >>> take.to_units("cm").units
    'cm'
    """

    positions: np.ndarray
    marker_names: list[str]
    frame_rate: float
    units: str = "mm"
    up_axis: str = "y"
    source: str = field(default="<array>")

    def __post_init__(self) -> None:
        where = self.source
        try:
            positions = np.asarray(self.positions)
        except (TypeError, ValueError) as exc:
            raise FaceDriveError(f"{where}: marker positions are not numeric ({exc})") from None
        if positions.dtype.kind not in "iuf":  # complex would lose its imaginary part, strings would be parsed
            raise FaceDriveError(f"{where}: marker positions must be real numbers, got an array of {positions.dtype}")
        positions = positions.astype(np.float64, copy=False)  # no second copy of a long take
        if positions.ndim != 3 or positions.shape[2] != 3:
            raise FaceDriveError(f"{where}: marker positions must have shape (F, m, 3), got {positions.shape}")
        if positions.shape[0] == 0 or positions.shape[1] == 0:
            raise FaceDriveError(
                f"{where}: empty take ({positions.shape[0]} frames, {positions.shape[1]} markers)"
            )
        # in blocks of frames: whole-take masks would be (F, m, 3) more bytes beside a long take
        partial_blocks, empty = [], True
        for block in frame_blocks(positions.shape[0]):
            if np.isinf(positions[block]).any():
                raise FaceDriveError(f"{where}: marker positions hold infinite values (use NaN for missing)")
            nan = np.isnan(positions[block])
            missing = nan.all(axis=2)
            empty = empty and bool(missing.all())
            if (nan.any(axis=2) & ~missing).any():
                partial_blocks.append(block)
        if partial_blocks:
            # a sample is missing as a whole: one NaN coordinate makes the marker missing in that frame
            positions = positions.copy()
            for block in partial_blocks:
                part = positions[block]
                part[np.isnan(part).any(axis=2)] = np.nan
        if empty:
            raise FaceDriveError(f"{where}: empty take (every marker is missing in every frame)")
        names = [str(n) for n in self.marker_names]
        if len(names) != positions.shape[1]:
            raise FaceDriveError(
                f"{where}: {len(names)} marker names for {positions.shape[1]} markers"
            )
        seen: set[str] = set()
        for name in names:
            if not name.strip():
                raise FaceDriveError(f"{where}: a marker name is empty")
            if name in seen:
                raise FaceDriveError(f"{where}: marker name '{name}' appears twice")
            seen.add(name)
        self.positions = positions
        self.marker_names = names
        self.frame_rate = _normalised_rate(self.frame_rate, where)
        _check_key_times(self.frame_rate, positions.shape[0], where)
        self.units = _normalised_units(self.units, where)
        self.up_axis = _normalised_up_axis(self.up_axis, where)

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_markers(self) -> int:
        return int(self.positions.shape[1])

    @property
    def duration(self) -> float:
        """Seconds from the first to one frame past the last: ``n_frames / frame_rate``."""
        return self.n_frames / self.frame_rate

    @property
    def times(self) -> np.ndarray:
        """Time of each frame in seconds, shape (F,), starting at 0."""
        return np.arange(self.n_frames) / self.frame_rate

    @property
    def present(self) -> np.ndarray:
        """(F, m) bool mask: True where the marker was seen in that frame."""
        return ~np.isnan(self.positions[..., 0])

    def largest_coordinate(self) -> float:
        """The largest ``|coordinate|`` of a present sample (0 when none), a block of frames at a time.

        Examples
        --------
        >>> import numpy as np
        >>> Take(np.array([[[1.0, -7.0, np.nan]]]), ["a"], frame_rate=30.0).largest_coordinate()
        0.0
        """
        largest = 0.0
        for block in frame_blocks(self.n_frames):
            part = np.abs(self.positions[block])
            largest = max(largest, float(part.max(initial=0.0, where=~np.isnan(part))))
        return largest

    def present_counts(self) -> np.ndarray:
        """(m,) int64: in how many frames each marker was seen (``present.sum(axis=0)`` without the mask).

        Examples
        --------
        >>> import numpy as np
        >>> positions = np.zeros((3, 2, 3)); positions[1:, 1] = np.nan
        >>> Take(positions, ["a", "b"], frame_rate=30.0).present_counts().tolist()
        [3, 1]
        """
        counts = np.zeros(self.n_markers, dtype=np.int64)
        for block in frame_blocks(self.n_frames):
            counts += (~np.isnan(self.positions[block, :, 0])).sum(axis=0)
        return counts

    def marker_index(self, names) -> np.ndarray:
        """Column indices (k,) of the named markers; FaceDriveError naming any the take lacks."""
        lookup = {n: i for i, n in enumerate(self.marker_names)}
        names = [names] if isinstance(names, str) else list(names)
        absent = [n for n in names if n not in lookup]
        if absent:
            raise FaceDriveError(f"{self.source}: no marker named {quoted_list(absent)}")
        return np.array([lookup[n] for n in names], dtype=np.int64)

    def select(self, markers=None, frames=None) -> "Take":
        """A take of some markers (names) and/or frames (a slice or index array)."""
        positions = self.positions
        names = self.marker_names
        if markers is not None:
            columns = self.marker_index(markers)
            positions = positions[:, columns]
            names = [self.marker_names[c] for c in columns]
        if frames is not None:
            positions = positions[frames]
        return replace(self, positions=positions, marker_names=list(names))

    def to_units(self, units: str, *, in_place: bool = False) -> "Take":
        """The same take in another length unit ('mm', 'cm' or 'm').

        With ``in_place`` the numbers are converted in this take's own positions array (no
        copy of a long take): the take this is called on must not be used afterwards.
        """
        units = _normalised_units(units, "units")
        if units == self.units:  # shares the positions: no copy of a long take
            return replace(self)
        factor = UNITS[self.units] / UNITS[units]
        if not in_place:
            return replace(self, positions=self.positions * factor, units=units)
        positions = _writeable(self.positions)
        for block in frame_blocks(self.n_frames):
            positions[block] *= factor
        return replace(self, positions=positions, units=units)

    def to_up_axis(self, up_axis: str, *, in_place: bool = False) -> "Take":
        """The same take rotated so that ``up_axis`` ('y' or 'z') points up.

        Z-up to Y-up is the proper (right-handed) rotation ``(x, y, z) -> (x, z, -y)``, the
        usual lab-frame (x right, y forward, z up) to graphics-frame (y up, z toward the
        viewer) change; Y-up to Z-up is its inverse. ``in_place`` as for :meth:`to_units`.
        """
        up_axis = _normalised_up_axis(up_axis, "up_axis")
        if up_axis == self.up_axis:  # shares the positions: no copy of a long take
            return replace(self)
        rotation = _Z_UP_TO_Y_UP if up_axis == "y" else _Z_UP_TO_Y_UP.T
        if not in_place:
            return replace(self, positions=self.positions @ rotation.T, up_axis=up_axis)
        positions = _writeable(self.positions)
        for block in frame_blocks(self.n_frames):
            positions[block] = positions[block] @ rotation.T
        return replace(self, positions=positions, up_axis=up_axis)


#: Frames a whole-take step handles at once: bounds its temporaries beside a long take.
FRAME_BLOCK = 2048


def frame_blocks(n_frames: int, block: int = FRAME_BLOCK):
    """Slices of ``block`` frames covering ``range(n_frames)``: a loop over blocks, never over frames.

    Examples
    --------
    >>> list(frame_blocks(5, 2))
    [slice(0, 2, None), slice(2, 4, None), slice(4, 6, None)]
    """
    return [slice(start, start + block) for start in range(0, n_frames, block)]


def _writeable(positions: np.ndarray) -> np.ndarray:
    """The array itself where it may be overwritten, else a copy (a read-only buffer)."""
    return positions if positions.flags.writeable else positions.copy()


# --------------------------------------------------------------------------------------------
# reading


def read_take(path, *, units: str | None = None, up_axis: str | None = None,
              frame_rate: float | None = None) -> Take:
    """Read a motion-capture take from a C3D, TRC, CSV, NPY or NPZ file.

    Parameters
    ----------
    path : str or Path
        The file; its suffix picks the format (see :data:`TAKE_SUFFIXES`).
    units : {'mm', 'cm', 'm'}, optional
        The length unit of the numbers in the file. Required where the file does not state
        it (CSV, NPY); overrides what the file states.
    up_axis : {'y', 'z'}, optional
        The up axis of the capture frame; default: what the file states (C3D
        ``POINT:Y_SCREEN``, NPZ ``up_axis``), else 'y'.
    frame_rate : float, optional
        Frames per second. Required where the file gives none (NPY, CSV without a ``time``
        column); overrides what the file states.

    Returns
    -------
    Take
        Positions (F, m, 3) with NaN for missing samples.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from pathlib import Path
    >>> from facedrive.motion import Take, read_take, write_trc
    >>> take = Take(np.arange(12.0).reshape(2, 2, 3), ["a", "b"], frame_rate=60.0, units="mm")
    >>> path = Path(tempfile.mkdtemp()) / "take.trc"
    >>> write_trc(path, take)
    >>> back = read_take(path)
    >>> back.marker_names, back.frame_rate, back.units
    (['a', 'b'], 60.0, 'mm')
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in TAKE_SUFFIXES:
        raise FaceDriveError(
            f"{path}: unknown take format '{path.suffix}' (expected one of {', '.join(TAKE_SUFFIXES)})"
        )
    if not path.exists():
        raise FaceDriveError(f"{path}: no such file")
    if not path.is_file():  # a folder, a FIFO or a device: its size says nothing about what a read would take
        raise FaceDriveError(f"{path}: not a regular file")
    if path.stat().st_size == 0:
        raise FaceDriveError(f"{path}: the file is empty")
    where = str(path)
    if units is not None:
        units = _normalised_units(units, f"{where}: units option")
    if up_axis is not None:
        up_axis = _normalised_up_axis(up_axis, f"{where}: up_axis option")
    if frame_rate is not None:
        frame_rate = _normalised_rate(frame_rate, f"{where}: frame_rate option")
    reader = {".c3d": _read_c3d, ".trc": _read_trc, ".csv": _read_csv,
              ".npy": _read_npy, ".npz": _read_npz}[suffix]
    positions, names, stated = reader(path)
    rate = frame_rate if frame_rate is not None else stated.get("frame_rate")
    if rate is None:
        raise FaceDriveError(f"{where}: the file gives no frame rate; pass frame_rate= (--frame-rate)")
    unit = units if units is not None else stated.get("units")
    if unit is None:
        raise FaceDriveError(f"{where}: the file does not state its length unit; pass units= (--units mm, cm or m)")
    axis = up_axis if up_axis is not None else stated.get("up_axis", "y")
    return Take(positions, names, rate, _normalised_units(unit, f"{where}: stated units"),
                _normalised_up_axis(axis, f"{where}: stated up axis"), source=where)


def _read_c3d(path: Path):
    from . import _c3d_sandbox

    where = str(path)
    # untrusted bytes: check the structure here, then let ezc3d parse in a sandboxed child
    layout = _c3d_sandbox.check_structure(path)
    long_frames, where_stated = _c3d_long_frames(layout, where)
    # ezc3d quietly reads what is there of a cut file and rewrites its header to match
    promised, needed = _c3d_promised_size(path, long_frames)
    if needed is None and layout["point_frames"]:
        # a take of 65535 frames or more states its length only in POINT:FRAMES
        promised, needed = _c3d_promised_size(path, int(layout["point_frames"]))
        where_stated = "POINT:FRAMES"
    if needed is not None and path.stat().st_size < needed:
        raise FaceDriveError(
            f"{where}: truncated C3D file ({path.stat().st_size} bytes; its {where_stated} promises {promised} "
            f"frames in {needed} bytes)"
        )
    if long_frames is None and promised >= _C3D_MAX_SHORT_FRAMES:
        _refuse_unstated_long_take(path)
    parsed = _c3d_sandbox.parse(path, long_frames)
    points = parsed["points"]
    if points.ndim != 3 or points.shape[0] < 3:
        raise FaceDriveError(f"{where}: the C3D file holds no 3D point data")
    params = parsed["point"]
    names = _c3d_strings(params, "LABELS")
    if points.shape[1] != len(names):
        raise FaceDriveError(f"{where}: {points.shape[1]} points but {len(names)} labels")
    if points.shape[1] == 0 or points.shape[2] == 0:
        raise FaceDriveError(f"{where}: empty take ({points.shape[2]} frames, {points.shape[1]} points)")
    positions = np.transpose(points[:3], (2, 1, 0)).copy()  # (4, m, F) -> (F, m, 3)
    residuals = parsed["residuals"]
    if np.size(residuals) and np.shape(residuals)[1:] == points.shape[1:]:
        positions[np.asarray(residuals)[0].T < 0] = np.nan
    stated: dict = {}
    rate = _float_or_none(params["RATE"][0]) if params.get("RATE") else None
    if rate is not None and rate > 0:
        stated["frame_rate"] = float(str(np.float32(rate)))  # C3D stores float32: 59.94 comes back as 59.9399986
    units = _c3d_strings(params, "UNITS")
    if units and units[0].strip():
        stated["units"] = units[0]
    y_screen = _c3d_strings(params, "Y_SCREEN")
    if y_screen and y_screen[0].strip().lower().lstrip("+-") in ("y", "z"):
        stated["up_axis"] = y_screen[0].strip().lower().lstrip("+-")
    return positions, [n.strip() for n in names], stated


#: The most frames the C3D header's 16-bit frame numbers and POINT:FRAMES can count.
_C3D_MAX_SHORT_FRAMES = 65535


def _c3d_long_frames(layout: dict, where: str) -> tuple[int | None, str]:
    """The frame count of a take past 65,535 frames (None for a short one) and where the file states it.

    Such a take states its length in TRIAL:ACTUAL_START_FIELD / ACTUAL_END_FIELD (32-bit
    frame numbers, as Vicon writes them) and POINT:LONG_FRAMES (a float, as ezc3d and
    others read it); where both are present they must agree.
    """
    trial, long = layout.get("trial_frames"), layout.get("long_frames")
    if long is not None and (not np.isfinite(long) or long != round(long)):
        raise FaceDriveError(f"{where}: POINT:LONG_FRAMES is {long:g}, not a whole number of frames")
    if trial is not None and long is not None and trial != int(long) and max(trial, long) > _C3D_MAX_SHORT_FRAMES:
        raise FaceDriveError(
            f"{where}: TRIAL:ACTUAL_START_FIELD/ACTUAL_END_FIELD give {trial} frames but POINT:LONG_FRAMES "
            f"gives {int(long)}"
        )
    if trial is not None and trial > _C3D_MAX_SHORT_FRAMES:
        return trial, "TRIAL:ACTUAL_END_FIELD"
    if long is not None and long > _C3D_MAX_SHORT_FRAMES:
        return int(long), "POINT:LONG_FRAMES"
    return None, "header"


def _refuse_unstated_long_take(path: Path) -> None:
    """Refuse a file whose 16-bit frame count is full and whose data runs past it with no long count stated."""
    stated, needed = _c3d_promised_size(path, _C3D_MAX_SHORT_FRAMES)
    if needed is None:
        return
    frame_bytes = _c3d_promised_size(path, _C3D_MAX_SHORT_FRAMES + 1)[1] - needed
    # a writer may pad the data section to a whole 512-byte block: more than that is more frames
    if path.stat().st_size - needed >= max(frame_bytes, 512):
        raise FaceDriveError(
            f"{path}: the C3D file states {stated} frames, the most its 16-bit frame count holds, but holds data "
            "past them and states neither POINT:LONG_FRAMES nor TRIAL:ACTUAL_END_FIELD: its true length is "
            "unknown (refusing rather than dropping frames; rewrite it with facedrive.motion.write_c3d)"
        )


def _c3d_promised_size(path: Path, frames: int | None = None) -> tuple[int, int | None]:
    """Frame count and file size the raw C3D header promises (None where it cannot say).

    ``frames`` overrides the header's frame count (for long takes, whose count is POINT:FRAMES).
    """
    with open(path, "rb") as handle:
        header = handle.read(512)
        if len(header) < 512 or header[0] < 2:
            return 0, None
        handle.seek((header[0] - 1) * 512 + 3)
        processor = handle.read(1)
    if not processor or processor[0] not in (84, 85, 86):
        return 0, None
    order = ">" if processor[0] == 86 else "<"  # 84 Intel, 85 DEC: little-endian words; 86 MIPS
    n_points, analog_per_frame, first, last = np.frombuffer(header[2:10], dtype=f"{order}u2").astype(np.int64)
    data_start = int(np.frombuffer(header[16:18], dtype=f"{order}u2")[0])
    sign_byte = {84: header[15], 85: header[13], 86: header[12]}[processor[0]]
    bytes_per_value = 4 if sign_byte & 0x80 else 2  # a negative scale factor means float storage
    if frames is None:
        frames = int(last - first + 1)
        if last >= 65535:
            return max(frames, 0), None  # long takes keep their frame count elsewhere
    if frames <= 0 or data_start < 2:
        return max(frames, 0), None
    frame_bytes = (4 * int(n_points) + int(analog_per_frame)) * bytes_per_value
    return frames, (data_start - 1) * 512 + frames * frame_bytes


def _c3d_strings(params: dict, key: str) -> list[str]:
    values = list(params.get(key, []))
    i = 2
    while f"{key}{i}" in params:  # C3D splits long lists into LABELS, LABELS2, ...
        values.extend(params[f"{key}{i}"])
        i += 1
    return [str(v) for v in values]


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise FaceDriveError(f"{path}: not a text file (not UTF-8)") from None


def _numbers(cells: np.ndarray, where: str, what: str) -> np.ndarray:
    """Float array from a string array; empty cells (and 'nan') become NaN."""
    cells = np.char.strip(cells.astype(str))
    cells = np.where(cells == "", "nan", cells)
    try:
        return cells.astype(np.float64)
    except ValueError:
        for index in zip(*np.nonzero(np.ones(cells.shape, dtype=bool)), strict=True):
            try:
                float(cells[index])
            except ValueError:
                raise FaceDriveError(
                    f"{where}: {what} holds a non-numeric value '{cells[index]}' "
                    f"(row {index[0] + 1})"
                ) from None
        raise


def _rate_from_times(frames: np.ndarray, times: np.ndarray, where: str) -> float | None:
    """Frame rate from frame numbers and their times (a least-squares line, checked)."""
    ok = np.isfinite(times)
    frames, times = frames[ok].astype(np.float64), times[ok]
    if len(np.unique(frames)) < 2:
        return None  # one frame has no rate; read_take asks for frame_rate= if it needs one
    if not (np.abs(times) < 1e100).all():  # squares below would overflow: no frame rate comes from such times
        raise FaceDriveError(f"{where}: the time column holds values too large to be seconds")
    f0, t0 = frames.mean(), times.mean()
    spread = ((times - t0) ** 2).sum()
    slope = ((frames - f0) * (times - t0)).sum() / spread if spread > 0 else 0.0
    if not np.isfinite(slope) or slope <= 0:
        raise FaceDriveError(f"{where}: the time column does not increase with the frame number")
    off = np.abs(frames - f0 - slope * (times - t0)).max()
    if off > 0.05:
        raise FaceDriveError(
            f"{where}: the time column is not uniformly sampled (a frame is {off:.2f} frames off)"
        )
    nearest = round(slope)
    return float(nearest) if nearest > 0 and abs(slope - nearest) < 1e-4 * slope else float(slope)


def _read_trc(path: Path):
    where = str(path)
    lines = _read_text(path).splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise FaceDriveError(f"{where}: not a TRC file (no 'PathFileType' header line)")
    keys = [k.strip() for k in lines[1].split("\t")]
    values = [v.strip() for v in lines[2].split("\t")]
    meta = dict(zip(keys, values, strict=False))  # a short value line leaves keys out
    name_cells = lines[3].split("\t")
    if len(name_cells) < 2 or name_cells[0].strip().lower() not in ("frame#", "frame"):
        raise FaceDriveError(f"{where}: the fourth line must start with 'Frame#' and 'Time'")
    names = [c.strip() for c in name_cells[2:] if c.strip()]
    if not names:
        raise FaceDriveError(f"{where}: the TRC header names no markers")
    stated_count = meta.get("NumMarkers", "")
    if stated_count.isdigit() and int(stated_count) != len(names):
        raise FaceDriveError(
            f"{where}: inconsistent header: NumMarkers is {stated_count} but {len(names)} marker names follow"
        )
    width = 2 + 3 * len(names)
    rows = [line.split("\t") for line in lines[5:] if line.strip()]
    if not rows:
        raise FaceDriveError(f"{where}: empty take (no data rows)")
    # short rows are padded to the header's width; a cell costs about 64 bytes (a pointer, its text, its number)
    check_allocation(float(len(rows)) * width * 64, where,
                     f"{len(rows)} rows of {len(names)} markers each ({width} cells a row)")
    for r, row in enumerate(rows):
        if len(row) > width and any(c.strip() for c in row[width:]):
            raise FaceDriveError(
                f"{where}: inconsistent columns: data row {r + 1} has {len(row)} cells, the header "
                f"describes {width}"
            )
    # trailing missing markers are often left off a row entirely
    cells = np.array([row[:width] + [""] * (width - len(row)) for row in rows], dtype=object)
    data = _numbers(cells, where, "the data")
    stated_frames = meta.get("NumFrames", "")
    if stated_frames.isdigit() and int(stated_frames) != len(rows):
        raise FaceDriveError(
            f"{where}: the header says NumFrames {stated_frames} but the file holds {len(rows)} rows "
            "(truncated?)"
        )
    stated: dict = {}
    rate = _float_or_none(meta.get("DataRate"))
    if rate is not None and rate > 0:
        stated["frame_rate"] = rate
    elif np.isfinite(data[:, 1]).sum() >= 2:
        stated["frame_rate"] = _rate_from_times(np.arange(len(rows)), data[:, 1], where)
    if meta.get("Units"):
        stated["units"] = meta["Units"]
    positions = data[:, 2:].reshape(len(rows), len(names), 3)
    return positions, names, stated


def _float_or_none(text) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if np.isfinite(value) else None


_AXIS_COLUMN = re.compile(r"^(?P<name>.+?)\s*[_:.\s]\s*(?P<axis>[xyz])$", re.IGNORECASE)


def _read_csv(path: Path):
    where = str(path)
    rows = [row for row in csv.reader(io.StringIO(_read_text(path))) if any(c.strip() for c in row)]
    if not rows:
        raise FaceDriveError(f"{where}: empty take (no rows)")
    header = [h.strip() for h in rows[0]]
    body = rows[1:]
    if not body:
        raise FaceDriveError(f"{where}: empty take (a header but no data rows)")
    for r, row in enumerate(body):
        if len(row) != len(header):
            raise FaceDriveError(
                f"{where}: inconsistent columns: row {r + 2} has {len(row)} cells, the header has {len(header)}"
            )
    cells = np.array(body, dtype=object)
    lower = [h.lower().rstrip("#") for h in header]
    if "marker" in lower:
        return _read_csv_long(cells, lower, where)
    return _read_csv_wide(cells, header, lower, where)


def _column(lower: list[str], *names: str) -> int | None:
    for name in names:
        if name in lower:
            return lower.index(name)
    return None


def _frame_numbers(frames: np.ndarray, where: str) -> np.ndarray:
    """The frame column as int64: whole numbers that float64 holds exactly (|n| <= 2**53), else refused."""
    if not np.isfinite(frames).all() or (frames != np.round(frames)).any():
        raise FaceDriveError(f"{where}: the frame column must hold whole numbers in every row")
    if (np.abs(frames) > 2.0**53).any():
        raise FaceDriveError(f"{where}: a frame number of {np.abs(frames).max():.3g} (at most 2**53 are read)")
    return frames.astype(np.int64)


def _check_frame_span(frames: np.ndarray, n_markers: int, where: str) -> None:
    """Refuse frame numbers whose span (missing frames are filled with NaN) would not fit the read budget."""
    span = float(frames.max()) - float(frames.min()) + 1
    check_allocation(span * n_markers * 3 * 8, where,
                     f"frame numbers {int(frames.min())}..{int(frames.max())} ({span:.0f} frames x {n_markers} markers)")


def _read_csv_long(cells: np.ndarray, lower: list[str], where: str):
    columns = {key: _column(lower, key) for key in ("frame", "marker", "x", "y", "z")}
    absent = [key for key, col in columns.items() if col is None]
    if absent:
        raise FaceDriveError(
            f"{where}: a long-layout CSV needs columns frame, marker, x, y, z; missing {', '.join(absent)}"
        )
    frames_f = _numbers(cells[:, columns["frame"]], where, "the frame column")
    frames = _frame_numbers(frames_f, where)
    labels = np.char.strip(cells[:, columns["marker"]].astype(str))
    if (labels == "").any():
        raise FaceDriveError(f"{where}: row {int(np.argmax(labels == '')) + 2} has an empty marker name")
    xyz = _numbers(cells[:, [columns["x"], columns["y"], columns["z"]]], where, "the x, y, z columns")
    unique, first, marker_of_row = np.unique(labels, return_index=True, return_inverse=True)
    order = np.argsort(first)  # markers in order of first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    column_of_row = rank[marker_of_row]
    f0 = frames.min()
    _check_frame_span(frames, len(unique), where)
    n_frames = int(frames.max() - f0 + 1)
    slot = (frames - f0) * len(unique) + column_of_row
    if len(np.unique(slot)) != len(slot):
        dup = int(np.flatnonzero(np.bincount(slot) > 1)[0])
        raise FaceDriveError(
            f"{where}: marker '{unique[order[dup % len(unique)]]}' appears twice in frame {dup // len(unique) + f0}"
        )
    positions = np.full((n_frames * len(unique), 3), np.nan)
    positions[slot] = xyz
    stated = {}
    time_col = _column(lower, "time")
    if time_col is not None:
        stated["frame_rate"] = _rate_from_times(frames, _numbers(cells[:, time_col], where, "the time column"), where)
    return positions.reshape(n_frames, len(unique), 3), [str(unique[i]) for i in order], stated


def _read_csv_wide(cells: np.ndarray, header: list[str], lower: list[str], where: str):
    frame_col, time_col = _column(lower, "frame"), _column(lower, "time")
    names: list[str] = []
    axes: dict[str, dict[str, int]] = {}
    for c, title in enumerate(header):
        if c in (frame_col, time_col):
            continue
        match = _AXIS_COLUMN.match(title)
        if match is None:
            raise FaceDriveError(
                f"{where}: inconsistent columns: '{title}' is neither frame, time nor <marker>_x/_y/_z"
            )
        name, axis = match.group("name").strip(), match.group("axis").lower()
        if name not in axes:
            names.append(name)
            axes[name] = {}
        if axis in axes[name]:
            raise FaceDriveError(f"{where}: inconsistent columns: marker '{name}' has two {axis} columns")
        axes[name][axis] = c
    if not names:
        raise FaceDriveError(f"{where}: empty take (no marker columns)")
    for name in names:
        lacking = [a for a in "xyz" if a not in axes[name]]
        if lacking:
            raise FaceDriveError(
                f"{where}: inconsistent columns: marker '{name}' has no {', '.join(lacking)} column"
            )
    order = [axes[name][a] for name in names for a in "xyz"]
    xyz = _numbers(cells[:, order], where, "the marker columns").reshape(len(cells), len(names), 3)
    if frame_col is not None:
        frames_f = _numbers(cells[:, frame_col], where, "the frame column")
        frames = _frame_numbers(frames_f, where)
        if len(np.unique(frames)) != len(frames):
            raise FaceDriveError(f"{where}: a frame number appears in two rows")
        _check_frame_span(frames, len(names), where)
        positions = np.full((int(frames.max() - frames.min() + 1), len(names), 3), np.nan)
        positions[frames - frames.min()] = xyz
    else:
        frames = np.arange(len(cells))
        positions = xyz
    stated = {}
    if time_col is not None:
        stated["frame_rate"] = _rate_from_times(frames, _numbers(cells[:, time_col], where, "the time column"), where)
    return positions, names, stated


def _default_names(count: int) -> list[str]:
    return [f"M{j:03d}" for j in range(count)]


def _read_npy(path: Path):
    positions = load_npy(path)
    if positions.ndim != 3:
        raise FaceDriveError(f"{path}: expected an (F, m, 3) array, got shape {positions.shape}")
    return positions, _default_names(positions.shape[1]), {}


def _read_npz(path: Path):
    data = load_npz(path)
    if "positions" not in data:
        raise FaceDriveError(f"{path}: the archive has no 'positions' array (keys: {', '.join(data) or 'none'})")
    positions = data["positions"]
    if positions.ndim != 3:
        raise FaceDriveError(f"{path}: 'positions' must have shape (F, m, 3), got {positions.shape}")
    names = ([str(n) for n in data["marker_names"]] if "marker_names" in data
             else _default_names(positions.shape[1]))
    stated = {}
    for key in ("frame_rate", "units", "up_axis"):
        if key in data:
            stated[key] = data[key].item() if data[key].ndim == 0 else data[key].ravel()[0]
    if "units" in stated:
        stated["units"] = str(stated["units"])
    return positions, names, stated


# --------------------------------------------------------------------------------------------
# writing


def write_take(path, take: Take) -> None:
    """Write a take in the format its suffix names (.c3d, .trc, .csv (wide) or .npz), atomically.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from pathlib import Path
    >>> from facedrive.motion import Take, read_take, write_take
    >>> take = Take(np.ones((3, 1, 3)), ["a"], frame_rate=30.0, units="cm")
    >>> path = Path(tempfile.mkdtemp()) / "take.npz"
    >>> write_take(path, take)
    >>> read_take(path).units
    'cm'
    """
    path = Path(path)
    suffix = path.suffix.lower()
    writers = {".c3d": write_c3d, ".trc": write_trc, ".csv": write_csv, ".npz": _write_npz}
    if suffix not in writers:
        raise FaceDriveError(f"{path}: cannot write takes as '{path.suffix}' (use .c3d, .trc, .csv or .npz)")
    writers[suffix](path, take)


def _checked_take(take) -> Take:
    if not isinstance(take, Take):
        raise FaceDriveError(f"take: expected a facedrive.motion.Take, got {type(take).__name__}")
    return take


def write_c3d(path, take: Take) -> None:
    """Write a take as a C3D file (float storage; missing samples get residual -1).

    Parameters
    ----------
    path : str or Path
    take : Take

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from pathlib import Path
    >>> from facedrive.motion import Take, read_take, write_c3d
    >>> positions = np.zeros((2, 1, 3)); positions[1] = np.nan
    >>> path = Path(tempfile.mkdtemp()) / "take.c3d"
    >>> write_c3d(path, Take(positions, ["a"], frame_rate=120.0, units="mm"))
    >>> bool(np.isnan(read_take(path).positions[1]).all())
    True
    """
    import ezc3d

    take = _checked_take(take)
    for name in take.marker_names:
        if not name.isascii():
            raise FaceDriveError(f"{path}: C3D labels must be ASCII, got '{name}'")
    c3d = ezc3d.c3d()
    missing = ~take.present  # (F, m)
    points = np.ones((4, take.n_markers, take.n_frames))
    points[:3] = np.where(missing[..., None], 0.0, take.positions).transpose(2, 1, 0)
    residuals = np.where(missing.T, -1.0, 0.0)[None]
    c3d["parameters"]["POINT"]["RATE"]["value"] = [take.frame_rate]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(take.marker_names)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [take.units]
    c3d.add_parameter("POINT", "X_SCREEN", "+X")
    c3d.add_parameter("POINT", "Y_SCREEN", "+Y" if take.up_axis == "y" else "+Z")
    c3d["data"]["points"] = points
    c3d["data"]["meta_points"] = {"residuals": residuals}
    if take.n_frames > _C3D_MAX_SHORT_FRAMES:
        # the header's frame numbers and POINT:FRAMES are 16-bit: state a long take's length
        # as the standard allows, in POINT:LONG_FRAMES and the 32-bit TRIAL fields
        c3d.add_parameter("POINT", "LONG_FRAMES", [float(take.n_frames)])
        for name, frame in (("ACTUAL_START_FIELD", 1), ("ACTUAL_END_FIELD", take.n_frames)):
            # an INT parameter: ezc3d's add_parameter would store a list of ints as floats
            field_words = ezc3d.ezc3d.Parameter(name, "")
            field_words.set(ezc3d.ezc3d.VecInt(_c3d_field_words(frame)), ezc3d.ezc3d.VecUInt([2]))
            c3d["parameters"].add_parameter("TRIAL", field_words)

    def write_to(tmp: Path) -> None:
        # ezc3d appends '.c3d' to any other name; write there, then move onto the temp file
        target = tmp if str(tmp).endswith(".c3d") else Path(str(tmp) + ".c3d")
        try:
            c3d.write(str(target))
            if target != tmp:
                os.replace(target, tmp)
        finally:
            if target != tmp:
                target.unlink(missing_ok=True)

    atomic_write(path, write_to)


def _c3d_field_words(frame: int) -> list[int]:
    """A 32-bit frame number as the two signed 16-bit words C3D integer parameters hold, low word first."""
    low, high = frame % 65536, frame // 65536
    return [low - 65536 if low > 32767 else low, high - 65536 if high > 32767 else high]


def _number_block(values: np.ndarray, separator: str) -> list[str]:
    """Rows of numbers in their shortest round-trip form (``repr``), one format call for the whole array; NaN -> ''."""
    values = np.asarray(values, dtype=np.float64)
    row = separator.join(["%r"] * values.shape[1])
    text = ((row + "\n") * values.shape[0]) % tuple(values.ravel().tolist())
    return text.replace("nan", "").splitlines()


def write_trc(path, take: Take) -> None:
    """Write a take as an OpenSim / Motion Analysis TRC file (empty cells for missing samples).

    Parameters
    ----------
    path : str or Path
    take : Take

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from pathlib import Path
    >>> from facedrive.motion import Take, read_take, write_trc
    >>> path = Path(tempfile.mkdtemp()) / "take.trc"
    >>> write_trc(path, Take(np.ones((2, 1, 3)), ["a"], frame_rate=50.0, units="m"))
    >>> read_take(path).positions.shape
    (2, 1, 3)
    """
    take = _checked_take(take)
    for name in take.marker_names:
        if "\t" in name:
            raise FaceDriveError(f"{path}: TRC marker names cannot hold tabs ('{name}')")
    rate = f"{take.frame_rate:g}"
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate}\t{rate}\t{take.n_frames}\t{take.n_markers}\t{take.units}\t{rate}\t1\t{take.n_frames}",
        "Frame#\tTime\t" + "\t".join(f"{name}\t\t" for name in take.marker_names).rstrip("\t"),
        "\t\t" + "\t".join(f"X{j + 1}\tY{j + 1}\tZ{j + 1}" for j in range(take.n_markers)),
        "",
    ]
    data = _number_block(take.positions.reshape(take.n_frames, -1), "\t")
    times = _number_block(take.times[:, None], "\t")
    lines += [f"{f + 1}\t{t}\t{row}" for f, (t, row) in enumerate(zip(times, data, strict=True))]
    text = "\n".join(lines) + "\n"
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def write_csv(path, take: Take, *, layout: str = "wide") -> None:
    """Write a take as CSV, ``layout='wide'`` (one row per frame) or ``'long'`` (per frame and marker).

    Both layouts carry ``frame`` and ``time`` columns (the time gives the frame rate back);
    missing samples are empty cells. CSV has no place for units or the up axis: pass them
    to :func:`read_take` when reading it back.

    Parameters
    ----------
    path : str or Path
    take : Take
    layout : {'wide', 'long'}

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from pathlib import Path
    >>> from facedrive.motion import Take, read_take, write_csv
    >>> path = Path(tempfile.mkdtemp()) / "take.csv"
    >>> write_csv(path, Take(np.ones((2, 1, 3)), ["a"], frame_rate=25.0), layout="long")
    >>> read_take(path, units="mm").frame_rate
    25.0
    """
    take = _checked_take(take)
    one_of(layout, CSV_LAYOUTS, "layout")
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    if layout == "wide":
        writer.writerow(["frame", "time"] + [f"{n}_{a}" for n in take.marker_names for a in "xyz"])
        prefix = [f"{f},{t}" for f, t in zip(range(take.n_frames), _number_block(take.times[:, None], ","),
                                              strict=True)]
        rows = _number_block(take.positions.reshape(take.n_frames, -1), ",")
        body = "".join(f"{p},{r}\n" for p, r in zip(prefix, rows, strict=True))
    else:
        writer.writerow(["frame", "time", "marker", "x", "y", "z"])
        frame_of_row = np.repeat(np.arange(take.n_frames), take.n_markers)
        times = _number_block(take.times[frame_of_row][:, None], ",")
        names_out = io.StringIO()
        csv.writer(names_out, lineterminator="\n").writerows([[n] for n in take.marker_names])
        quoted = names_out.getvalue().splitlines() * take.n_frames
        rows = _number_block(take.positions.reshape(-1, 3), ",")
        body = "".join(f"{f},{t},{n},{r}\n" for f, t, n, r in zip(frame_of_row, times, quoted, rows, strict=True))
    text = buffer.getvalue() + body
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _write_npz(path, take: Take) -> None:
    take = _checked_take(take)

    def write_to(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez_compressed(
                handle, positions=take.positions, marker_names=np.array(take.marker_names),
                frame_rate=np.float64(take.frame_rate), units=np.array(take.units),
                up_axis=np.array(take.up_axis),
            )

    atomic_write(path, write_to)

