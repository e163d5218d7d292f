"""Which marker drives which point of the mesh: the one reader for name -> index files.

A *marker map* names, for each marker of a take, the point of the face mesh it drives:
either a vertex index, or a point on the surface given as a polygon and weights over its
corners (barycentric for a triangle, bilinear or mean-value for a quad; they sum to 1)::

    {"NoseHead": 4275, "Chin": {"face": 3120, "weights": [0.2, 0.5, 0.3, 0.0]}}

:func:`read_index_file` is the one reader of every name -> index file facedrive takes
(``--map``, ``--markers``, ``--anchors``, ``--landmarks``), so that every one accepts the
same formats and refuses the same mistakes:

* JSON: an object ``{"name": index, ...}`` (surface points where allowed), or a list
  ``[index, ...]``; a name given twice is refused (``json`` would silently keep the last);
* CSV / text: rows ``name,index`` (an optional header row), or indices separated by commas,
  whitespace or newlines; ``#`` starts a comment.

Indices are 0-based integers: booleans, floats (even ``2.0``) and negative numbers are
refused. :func:`resolve_marker_map` checks a map against a take and a mesh and returns the
take columns and a :class:`MarkerBinding` (the constraint rows of the solver's ``S``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import numbers
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..errors import FaceDriveError, quoted, quoted_list
from ..files import atomic_write
from ..limits import load_json
from ..surface_points import WEIGHT_TOLERANCE, SurfacePoints
from .io import Take

__all__ = [
    "SurfacePoint",
    "MarkerBinding",
    "read_index_file",
    "read_marker_map",
    "write_marker_map",
    "resolve_marker_map",
]



@dataclass(frozen=True)
class SurfacePoint:
    """A point on a polygon: ``sum_i weights[i] * vertex(corner i of face)``.

    Parameters
    ----------
    face : int
        Polygon index in the mesh's face order.
    weights : tuple of float
        One weight per corner, in the polygon's corner order; they sum to 1.

    Examples
    --------
    >>> SurfacePoint(3, (0.2, 0.3, 0.5))
    SurfacePoint(face=3, weights=(0.2, 0.3, 0.5))
    """

    face: int
    weights: tuple[float, ...]

    def as_json(self) -> dict:
        """The map-file form ``{"face": F, "weights": [...]}``."""
        return {"face": int(self.face), "weights": [float(w) for w in self.weights]}


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def _integer_entry(value, where: str, label: str) -> int:
    """An index from a file: a JSON integer, or a CSV / text cell holding one."""
    if isinstance(value, str):
        cell = value.strip()
        if cell.lstrip("+-").isdigit():
            value = int(cell)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        shown = quoted(value) if isinstance(value, str) else repr(value)  # !r in the braces would repr the quote
        raise FaceDriveError(f"{where}: {label}: index {shown} "
                             "is not an integer")
    value = int(value)
    if value < 0:
        raise FaceDriveError(f"{where}: {label}: index {value} is negative")
    return value


def _surface_point_entry(value: dict, where: str, label: str) -> SurfacePoint:
    if set(value) != {"face", "weights"}:
        raise FaceDriveError(f"{where}: {label}: a surface point is {{\"face\": F, \"weights\": [...]}}, "
                             f"got keys {sorted(value)}")
    face = _integer_entry(value["face"], where, f"{label} face")
    weights = value["weights"]
    if not isinstance(weights, list) or not 3 <= len(weights) <= 4 or not all(
            isinstance(w, numbers.Real) and not isinstance(w, bool) for w in weights):
        raise FaceDriveError(f"{where}: {label}: weights must be a list of 3 or 4 numbers, got {weights!r}")
    weights = tuple(float(w) for w in weights)
    if not all(math.isfinite(w) for w in weights):
        raise FaceDriveError(f"{where}: {label}: weights hold NaN or infinity")
    if abs(sum(weights) - 1.0) > WEIGHT_TOLERANCE:
        raise FaceDriveError(f"{where}: {label}: weights sum to {sum(weights):.9g}, not 1")
    if min(weights) < -WEIGHT_TOLERANCE:
        raise FaceDriveError(f"{where}: {label}: weight {min(weights):.6g} is negative (the point is off the face)")
    return SurfacePoint(face, weights)


def _unique_keys(where: str, pairs: list) -> dict:
    seen: dict = {}
    for key, value in pairs:
        if key in seen:
            raise FaceDriveError(f"{where}: name '{key}' is repeated")
        seen[key] = value
    return seen


def read_index_file(path, *, what: str = "vertex indices", surface_points: bool = False,
                    names_required: bool = False) -> tuple[list[str] | None, list]:
    """Read a name -> index file (or a bare index list): the one reader behind every option.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file holds, for messages (``"marker map"``, ``"anchors"``, ...).
    surface_points : bool
        Accept ``{"face": F, "weights": [...]}`` values (JSON objects only).
    names_required : bool
        Refuse a bare list of indices (a marker map must name its markers).

    Returns
    -------
    names : list of str, or None
        In file order; None for a bare list.
    values : list of int or SurfacePoint
        Checked to be non-negative integers (or well-formed surface points); their range is
        checked against a mesh by the caller.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "map.csv"
    >>> _ = p.write_text("marker,vertex\\nchin,12\\nnose,4\\n")
    >>> read_index_file(p)
    (['chin', 'nose'], [12, 4])
    """
    path = Path(path)
    where = str(path)
    if not path.exists():
        raise FaceDriveError(f"{where}: no such file")
    if not path.is_file():
        raise FaceDriveError(f"{where}: not a file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise FaceDriveError(f"{where}: cannot read ({exc.__class__.__name__}: {exc})") from None
    names: list[str] | None = None
    if path.suffix.lower() == ".json" or text.lstrip().startswith(("[", "{")):
        data = load_json(where, text=text, object_pairs_hook=lambda pairs: _unique_keys(where, pairs))
        if isinstance(data, dict):
            names = [str(k) for k in data]
            raw = list(data.values())
        elif isinstance(data, list):
            raw = data
        else:
            raise FaceDriveError(f"{where}: expected a JSON list of indices or an object name -> index")
        for value in raw:
            if isinstance(value, str):  # JSON has real integers: a quoted one is a mistake
                label = names[raw.index(value)] if names else f"entry {raw.index(value)}"
                raise FaceDriveError(f"{where}: {label}: index {quoted(value)} is not an integer")
    else:
        rows = [row for row in csv.reader(io.StringIO(text)) if row]
        rows = [[c.split("#", 1)[0].strip() for c in row] for row in rows]
        rows = [[c for c in row if c] for row in rows]
        rows = [row for row in rows if row]
        if rows and len(rows[0]) == 2 and not _is_number(rows[0][0]) and not _is_number(rows[0][1]):
            rows = rows[1:]  # a header row such as "marker,vertex"
        if rows and len(rows[0]) == 2 and not _is_number(rows[0][0]):
            for r, row in enumerate(rows):
                if len(row) != 2:
                    raise FaceDriveError(f"{where}: row {r + 1} has {len(row)} cells, expected name,index")
            pairs = _unique_keys(where, [(name, value) for name, value in rows])
            names, raw = list(pairs), list(pairs.values())
        else:
            raw = [tok for row in rows for cell in row for tok in cell.split()]
    if not raw:
        raise FaceDriveError(f"{where}: no {what} in the file")
    if names is None and names_required:
        raise FaceDriveError(f"{where}: a {what} must name its markers (a JSON object or name,index rows)")
    labels = names if names is not None else [f"entry {i}" for i in range(len(raw))]
    values: list = []
    for label, value in zip(labels, raw, strict=True):
        if isinstance(value, dict):
            if not surface_points:
                raise FaceDriveError(f"{where}: {label}: expected a vertex index, got a surface point")
            values.append(_surface_point_entry(value, where, label))
        else:
            values.append(_integer_entry(value, where, label))
    return names, values


def read_marker_map(path) -> dict[str, int | SurfacePoint]:
    """Read a marker map: marker name -> vertex index or :class:`SurfacePoint`.

    Formats as :func:`read_index_file`; surface points need JSON.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict of str -> int or SurfacePoint
        In file order.

    Examples
    --------
    >>> import json, tempfile
    >>> from pathlib import Path
    >>> from facedrive.motion import read_marker_map
    >>> path = Path(tempfile.mkdtemp()) / "map.json"
    >>> _ = path.write_text(json.dumps({"nose_tip": 4275, "chin": {"face": 7, "weights": [0.5, 0.5, 0]}}))
    >>> read_marker_map(path)
    {'nose_tip': 4275, 'chin': SurfacePoint(face=7, weights=(0.5, 0.5, 0.0))}
    """
    names, values = read_index_file(path, what="marker map", surface_points=True, names_required=True)
    return MarkerMap(zip(names, values, strict=True), source=str(path))


class MarkerMap(dict):
    """A marker map read from a file: a dict that also names its file (``source``) in messages.

    Examples
    --------
    >>> MarkerMap({"chin": 4}, source="map.json").source
    'map.json'
    """

    def __init__(self, *args, source: str = "marker map", **kwargs):
        super().__init__(*args, **kwargs)
        self.source = source


def write_marker_map(path, mapping: dict) -> None:
    """Write a marker map as JSON or CSV (by suffix), atomically; surface points need JSON.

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
    entries: dict = {}
    for name, value in dict(mapping).items():
        if isinstance(value, SurfacePoint):
            entries[str(name)] = value.as_json()
        else:
            entries[str(name)] = _integer_entry(value, "mapping", str(name))
    suffix = path.suffix.lower()
    if suffix == ".json":
        text = json.dumps(entries, indent=1) + "\n"
    elif suffix == ".csv":
        if any(isinstance(v, dict) for v in entries.values()):
            raise FaceDriveError(f"{path}: surface-point markers need a .json map, not .csv")
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["marker", "vertex"])
        writer.writerows(entries.items())
        text = buffer.getvalue()
    else:
        raise FaceDriveError(f"{path}: unknown marker-map format '{path.suffix}' (expected .json or .csv)")
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


@dataclass(frozen=True)
class MarkerBinding:
    """Where each mapped marker sits on the mesh: vertex indices, or surface points.

    Attributes
    ----------
    names : list of str
    markers : (m,) int64 array or SurfacePoints
        What every driver of :func:`facedrive.make_driver` takes: vertex indices when the
        map names vertices only, else :class:`facedrive.SurfacePoints` (vertex markers of a
        mixed map become one-hot points on a polygon that uses the vertex). Their rows are
        the sparse (m, N) matrix ``S`` of the constraint term (method.md eq. 16-20).
    mesh : Mesh or None
        The mesh (None for a vertex-only map resolved against a vertex count).
    """

    names: list
    markers: object
    mesh: object = None

    @property
    def n_markers(self) -> int:
        return len(self.names)

    @property
    def on_surface(self) -> bool:
        """True when the markers are surface points (not all vertices)."""
        return isinstance(self.markers, SurfacePoints)

    @property
    def vertices(self) -> np.ndarray:
        """(m,) int64: each marker's vertex, or the largest-weight corner of its surface point.

        What drivers that take vertex constraints only (biharmonic, ARAP in libigl)
        constrain for a surface point.
        """
        return self.markers.nearest_vertices(self.mesh) if self.on_surface else self.markers

    def weight_matrix(self) -> sp.csr_matrix:
        """The (m, N) sparse matrix ``S`` (3-4 entries a row for surface points, 1 for vertices)."""
        from ..surface_points import constraint_matrix

        if self.mesh is None:
            raise FaceDriveError("marker map: resolve it against the mesh (not a vertex count) for S")
        return constraint_matrix(self.markers, self.mesh)[0]

    def points(self, vertices) -> np.ndarray:
        """The markers' points on a mesh pose: (N, 3) -> (m, 3), (F, N, 3) -> (F, m, 3)."""
        vertices = np.asarray(vertices)
        if not self.on_surface:
            return vertices[..., self.markers, :]
        return self.markers.positions(self.mesh, vertices)

    def subset(self, keep) -> MarkerBinding:
        """The binding of the markers selected by ``keep`` (a boolean mask or indices)."""
        keep = np.arange(self.n_markers)[keep]
        names = [self.names[i] for i in keep]
        if not self.on_surface:
            return MarkerBinding(names, self.markers[keep], self.mesh)
        return MarkerBinding(names, SurfacePoints(self.markers.faces[keep], self.markers.weights[keep]), self.mesh)

    def as_mapping(self) -> dict:
        """name -> vertex index or :class:`SurfacePoint`, as :func:`write_marker_map` takes it."""
        if not self.on_surface:
            return {n: int(v) for n, v in zip(self.names, self.markers, strict=True)}
        sizes = np.count_nonzero(self.mesh.faces[self.markers.faces] >= 0, axis=1)
        return {n: SurfacePoint(int(f), tuple(float(x) for x in w[:k]))
                for n, f, w, k in zip(self.names, self.markers.faces, self.markers.weights, sizes, strict=True)}


def resolve_marker_map(take: Take, mapping: dict, mesh) -> tuple[np.ndarray, MarkerBinding]:
    """Match a marker map to a take and a mesh.

    A map name matches the take's marker of that name or, failing that, the one take marker
    named ``<subject>:<name>`` (the Vicon convention). Take markers the map does not name
    are left out (they may be head markers used only for stabilisation).

    Parameters
    ----------
    take : Take
    mapping : dict of str -> int or SurfacePoint
        E.g. from :func:`read_marker_map`.
    mesh : Mesh or int
        The mesh the markers drive; a vertex count is enough for a map of vertices only.

    Returns
    -------
    columns : (m,) int64
        Marker columns of ``take.positions``, in map order.
    binding : MarkerBinding
        Where each of those markers sits on the mesh (``binding.markers`` is what every
        driver takes: vertex indices, or :class:`facedrive.SurfacePoints`).

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.motion import Take, resolve_marker_map
    >>> take = Take(np.zeros((1, 3, 3)), ["a", "b", "c"], frame_rate=30.0)
    >>> columns, binding = resolve_marker_map(take, {"c": 10, "a": 4}, 100)
    >>> columns, binding.vertices
    (array([2, 0]), array([10,  4]))
    """
    from ..mesh import Mesh

    if not isinstance(take, Take):
        raise FaceDriveError(f"take: expected a facedrive.motion.Take, got {type(take).__name__}")
    where = getattr(mapping, "source", "marker map")
    mapping = dict(mapping)
    if not mapping:
        raise FaceDriveError(f"{where}: empty (it must name at least one marker)")
    faces = mesh.faces if isinstance(mesh, Mesh) else None
    n_vertices = mesh.n_vertices if isinstance(mesh, Mesh) else int(mesh)
    exact = {n: i for i, n in enumerate(take.marker_names)}
    by_suffix: dict[str, list[int]] = {}
    for i, n in enumerate(take.marker_names):
        if ":" in n:
            by_suffix.setdefault(n.rsplit(":", 1)[1], []).append(i)
    columns, absent = [], []
    for name in mapping:
        if name in exact:
            columns.append(exact[name])
        elif len(by_suffix.get(name, [])) == 1:
            columns.append(by_suffix[name][0])
        else:
            absent.append(name)
    if absent:
        raise FaceDriveError(
            f"{where}: {len(absent)} mapped markers are not in {take.source}: {quoted_list(absent)}"
        )
    names = list(mapping)
    m = len(names)
    surface = [j for j, v in enumerate(mapping.values()) if isinstance(v, SurfacePoint)]
    if surface and faces is None:
        raise FaceDriveError(f"{where}: marker {quoted(names[surface[0]])} is a surface point; pass the mesh, "
                             "not a count")
    vertex_of = np.full(m, -1, dtype=np.int64)
    for j, (name, value) in enumerate(mapping.items()):
        if isinstance(value, SurfacePoint):
            if not 0 <= value.face < len(faces):
                raise FaceDriveError(f"{where}: marker {quoted(name)} names face {value.face}, outside the mesh's "
                                     f"{len(faces)} faces")
            size = int(np.count_nonzero(faces[value.face] >= 0))
            if len(value.weights) != size:
                raise FaceDriveError(f"{where}: marker {quoted(name)} gives {len(value.weights)} weights for face "
                                     f"{value.face}, which has {size} corners")
            continue
        index = _integer_entry(value, where, f"marker {quoted(name)}")
        if index >= n_vertices:
            outside = sum(1 for v in mapping.values() if not isinstance(v, SurfacePoint) and int(v) >= n_vertices)
            raise FaceDriveError(
                f"{where}: marker {quoted(name)} maps to vertex {index}, outside the mesh's "
                f"{n_vertices} vertices ({outside} such markers)"
            )
        vertex_of[j] = index
    if surface:
        from ..surface_points import SurfacePoints as _Points

        width = faces.shape[1]
        face_of = np.zeros(m, dtype=np.int64)
        weights = np.zeros((m, width))
        for j in surface:
            point = mapping[names[j]]
            face_of[j] = point.face
            weights[j, : len(point.weights)] = point.weights
        plain = np.flatnonzero(vertex_of >= 0)
        if len(plain):  # vertex markers of a mixed map: one-hot points on a polygon of the vertex
            one_hot = _Points.from_vertices(vertex_of[plain], mesh)
            face_of[plain] = one_hot.faces
            weights[plain, : one_hot.weights.shape[1]] = one_hot.weights
        markers = _Points(face_of, weights)
        # two markers on one point would make S rank-deficient and the data contradictory
        S = markers.matrix(mesh).tocsr()
        S.sort_indices()
        seen_rows: dict = {}
        keys = []
        for j in range(m):  # one small key per marker, not per vertex
            row = slice(S.indptr[j], S.indptr[j + 1])
            keys.append(seen_rows.setdefault((tuple(S.indices[row]), tuple(np.round(S.data[row], 9))), j))
        first = np.unique(keys)
        inverse = np.searchsorted(first, keys)
        where = "the same point of the surface"
    else:
        markers = vertex_of
        _, first, inverse = np.unique(vertex_of, return_index=True, return_inverse=True)
        where = None
    inverse = np.asarray(inverse).ravel()
    if len(first) < m:
        b = int(np.flatnonzero(np.arange(m) != first[inverse])[0])
        a = int(first[inverse[b]])
        place = where or f"vertex {vertex_of[a]}"
        raise FaceDriveError(f"{where}: markers '{names[a]}' and '{names[b]}' both map to {place}")
    columns_arr = np.array(columns, dtype=np.int64)
    if len(np.unique(columns_arr)) != len(columns_arr):
        raise FaceDriveError("marker map: two map names match the same take marker")
    return columns_arr, MarkerBinding(names, markers, mesh if isinstance(mesh, Mesh) else None)
