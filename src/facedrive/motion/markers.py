"""Which marker drives which mesh vertex, and where markers are missing.

A *marker map* names, for each marker of a take, the feature vertex of the face mesh it
drives (``name -> vertex index``). It is stored as a JSON object or a two-column CSV
(``name,index``). :func:`resolve_marker_map` checks it against a take and a mesh and turns
it into the two index arrays the solver needs.

A *gap report* lists the runs of frames in which a marker is missing for longer than a
tolerance, and the frames in which every marker is missing: the driver can solve a frame
with the markers it has, but long gaps and empty frames are worth knowing about before a
take is used.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError
from ..files import atomic_write
from .io import Take, _name_list

__all__ = [
    "read_marker_map",
    "write_marker_map",
    "resolve_marker_map",
    "Gap",
    "GapReport",
    "gap_report",
]


def _index_value(value, where: str, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            return int(value)
        if isinstance(value, str) and value.strip().lstrip("+").isdigit():
            return int(value)
        raise FaceDriveError(f"{where}: marker '{name}' maps to {value!r}, not a vertex index")
    return int(value)


def read_marker_map(path) -> dict[str, int]:
    """Read a marker map (marker name -> vertex index) from JSON or CSV.

    JSON: one object ``{"name": index, ...}``. CSV: rows ``name,index``, with an optional
    header row (a first row whose index cell is not a number).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict of str -> int
        In file order.

    Examples
    --------
    >>> import json, tempfile
    >>> from pathlib import Path
    >>> from facedrive.motion import read_marker_map
    >>> path = Path(tempfile.mkdtemp()) / "map.json"
    >>> _ = path.write_text(json.dumps({"nose_tip": 4275, "chin": 1511}))
    >>> read_marker_map(path)
    {'nose_tip': 4275, 'chin': 1511}
    """
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise FaceDriveError(f"{where}: no such file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise FaceDriveError(f"{where}: not a text file (not UTF-8)") from None
    suffix = path.suffix.lower()
    if suffix == ".json":
        try:
            payload = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FaceDriveError(f"{where}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
        if not isinstance(payload, dict):
            raise FaceDriveError(f"{where}: a marker map must be a JSON object name -> vertex index")
        pairs = list(payload.items())
    elif suffix == ".csv":
        rows = [row for row in csv.reader(io.StringIO(text)) if any(c.strip() for c in row)]
        for r, row in enumerate(rows):
            if len(row) != 2:
                raise FaceDriveError(f"{where}: row {r + 1} has {len(row)} cells, expected name,index")
        if rows and not rows[0][1].strip().lstrip("+").isdigit():
            rows = rows[1:]  # a header row
        pairs = [(name.strip(), index.strip()) for name, index in rows]
    else:
        raise FaceDriveError(f"{where}: unknown marker-map format '{path.suffix}' (expected .json or .csv)")
    if not pairs:
        raise FaceDriveError(f"{where}: the marker map is empty")
    mapping: dict[str, int] = {}
    for name, value in pairs:
        name = str(name)
        if name in mapping:
            raise FaceDriveError(f"{where}: marker '{name}' is mapped twice")
        index = _index_value(value, where, name)
        if index < 0:
            raise FaceDriveError(f"{where}: marker '{name}' maps to negative vertex index {index}")
        mapping[name] = index
    return mapping


def write_marker_map(path, mapping: dict[str, int]) -> None:
    """Write a marker map as JSON or CSV (by suffix), atomically.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from facedrive.motion import read_marker_map, write_marker_map
    >>> path = Path(tempfile.mkdtemp()) / "map.csv"
    >>> write_marker_map(path, {"a": 3, "b": 7})
    >>> read_marker_map(path)
    {'a': 3, 'b': 7}
    """
    path = Path(path)
    entries = {str(k): _index_value(v, "mapping", str(k)) for k, v in dict(mapping).items()}
    if path.suffix.lower() == ".json":
        text = json.dumps(entries, indent=1) + "\n"
    elif path.suffix.lower() == ".csv":
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["marker", "vertex"])
        writer.writerows(entries.items())
        text = buffer.getvalue()
    else:
        raise FaceDriveError(f"{path}: unknown marker-map format '{path.suffix}' (expected .json or .csv)")
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def resolve_marker_map(take: Take, mapping: dict[str, int], n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Match a marker map to a take and a mesh.

    A map name matches the take's marker of that name or, failing that, the one take marker
    named ``<subject>:<name>`` (the Vicon convention). Take markers the map does not name
    are left out (they may be head markers used only for stabilisation).

    Parameters
    ----------
    take : Take
    mapping : dict of str -> int
        Marker name -> vertex index, e.g. from :func:`read_marker_map`.
    n_vertices : int
        Vertex count of the mesh the markers drive.

    Returns
    -------
    columns : (k,) int64
        Marker columns of ``take.positions``, in map order.
    vertices : (k,) int64
        The mesh vertex each of those markers drives.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.motion import Take, resolve_marker_map
    >>> take = Take(np.zeros((1, 3, 3)), ["a", "b", "c"], frame_rate=30.0)
    >>> resolve_marker_map(take, {"c": 10, "a": 4}, n_vertices=100)
    (array([2, 0]), array([10,  4]))
    """
    if not isinstance(take, Take):
        raise FaceDriveError(f"take: expected a facedrive.motion.Take, got {type(take).__name__}")
    mapping = dict(mapping)
    if not mapping:
        raise FaceDriveError("marker map: empty (it must name at least one marker)")
    n_vertices = int(n_vertices)
    exact = {n: i for i, n in enumerate(take.marker_names)}
    by_suffix: dict[str, list[int]] = {}
    for i, n in enumerate(take.marker_names):
        if ":" in n:
            by_suffix.setdefault(n.rsplit(":", 1)[1], []).append(i)
    columns, vertices, absent = [], [], []
    for name, value in mapping.items():
        if name in exact:
            columns.append(exact[name])
        elif len(by_suffix.get(name, [])) == 1:
            columns.append(by_suffix[name][0])
        else:
            absent.append(name)
            continue
        vertices.append(_index_value(value, "marker map", name))
    if absent:
        raise FaceDriveError(
            f"marker map: {len(absent)} mapped markers are not in {take.source}: {_name_list(absent)}"
        )
    vertices_arr = np.array(vertices, dtype=np.int64)
    names = list(mapping)
    outside = np.flatnonzero((vertices_arr < 0) | (vertices_arr >= n_vertices))
    if len(outside):
        j = int(outside[0])
        raise FaceDriveError(
            f"marker map: marker '{names[j]}' maps to vertex {vertices_arr[j]}, outside the mesh's "
            f"{n_vertices} vertices ({len(outside)} such markers)"
        )
    order = np.argsort(vertices_arr, kind="stable")
    repeated = np.flatnonzero(np.diff(vertices_arr[order]) == 0)
    if len(repeated):
        a, b = order[repeated[0]], order[repeated[0] + 1]
        raise FaceDriveError(
            f"marker map: markers '{names[a]}' and '{names[b]}' both map to vertex {vertices_arr[a]}"
        )
    columns_arr = np.array(columns, dtype=np.int64)
    if len(np.unique(columns_arr)) != len(columns_arr):
        raise FaceDriveError("marker map: two map names match the same take marker")
    return columns_arr, vertices_arr


@dataclass(frozen=True)
class Gap:
    """A run of frames ``start, ..., start + length - 1`` in which ``marker`` is missing."""

    marker: str
    start: int
    length: int


@dataclass(frozen=True)
class GapReport:
    """Gaps longer than ``max_gap_frames`` and the frames with no marker at all.

    Attributes
    ----------
    gaps : list of Gap
        Ordered by marker (take order), then start frame.
    empty_frames : (E,) int64
        Frames in which every marker is missing.
    missing_fraction : (m,) float64
        Fraction of frames in which each marker is missing.
    marker_names : list of str
    max_gap_frames : int
    n_frames : int
    """

    gaps: list[Gap]
    empty_frames: np.ndarray
    missing_fraction: np.ndarray
    marker_names: list[str]
    max_gap_frames: int
    n_frames: int

    @property
    def ok(self) -> bool:
        """True when there is no gap longer than allowed and no empty frame."""
        return not self.gaps and len(self.empty_frames) == 0

    def __str__(self) -> str:
        lines = [
            f"{len(self.gaps)} gaps longer than {self.max_gap_frames} frames in {self.n_frames} frames; "
            f"{len(self.empty_frames)} frames with no marker; "
            f"{100 * float(self.missing_fraction.mean()):.2f}% of samples missing"
        ]
        if len(self.empty_frames):
            starts, lengths = _runs(np.isin(np.arange(self.n_frames), self.empty_frames)[:, None])[1:]
            lines.append("  empty frames: " + ", ".join(
                f"{s}" if n == 1 else f"{s}-{s + n - 1}" for s, n in zip(starts, lengths)))
        for gap in self.gaps:
            lines.append(f"  {gap.marker}: frames {gap.start}-{gap.start + gap.length - 1} ({gap.length})")
        return "\n".join(lines)


def _runs(missing: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of True down each column of an (F, m) mask: (column, start, length), column-major."""
    padded = np.zeros((missing.shape[0] + 2, missing.shape[1]), dtype=np.int8)
    padded[1:-1] = missing
    step = np.diff(padded, axis=0).T  # (m, F + 1)
    column, start = np.nonzero(step == 1)
    _, end = np.nonzero(step == -1)  # same order: runs alternate start/end within a column
    return column, start, end - start


def gap_report(take: Take, max_gap_frames: int = 0) -> GapReport:
    """List the runs of missing samples longer than ``max_gap_frames``, and the empty frames.

    Parameters
    ----------
    take : Take
    max_gap_frames : int
        Longest tolerated run of missing frames per marker (0 reports every gap).

    Returns
    -------
    GapReport

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.motion import Take, gap_report
    >>> positions = np.zeros((10, 2, 3)); positions[3:7, 1] = np.nan
    >>> report = gap_report(Take(positions, ["a", "b"], frame_rate=30.0), max_gap_frames=2)
    >>> report.gaps
    [Gap(marker='b', start=3, length=4)]
    """
    if not isinstance(take, Take):
        raise FaceDriveError(f"take: expected a facedrive.motion.Take, got {type(take).__name__}")
    if isinstance(max_gap_frames, bool) or int(max_gap_frames) != max_gap_frames or max_gap_frames < 0:
        raise FaceDriveError(f"max_gap_frames: expected a whole number >= 0, got {max_gap_frames!r}")
    missing = ~take.present
    column, start, length = _runs(missing)
    keep = length > max_gap_frames
    gaps = [Gap(take.marker_names[c], int(s), int(n))
            for c, s, n in zip(column[keep], start[keep], length[keep])]
    return GapReport(
        gaps=gaps,
        empty_frames=np.flatnonzero(missing.all(axis=1)),
        missing_fraction=missing.mean(axis=0),
        marker_names=list(take.marker_names),
        max_gap_frames=int(max_gap_frames),
        n_frames=take.n_frames,
    )
