"""Stage 1 of the pipeline: the mesh in and out, with file order kept exactly.

A face driver must hand back the animator's own mesh: the same vertices in the same order
and the same polygons (quads stay quads), so that UVs, skin weights and blendshape targets
made for the source still fit the result. The two general mesh libraries do not keep that
for real face OBJ files: on the ICT-FaceKit OBJ, ``trimesh`` splits vertices along UV
seams (26,719 become 257,701) and triangulates the quads, and ``meshio`` refuses the file
because it holds more texture coordinates than vertices. OBJ is therefore read and written
here (vectorised with numpy, texture coordinates kept); PLY, OFF, STL, VTK and VTU go through
``meshio``, whose cell blocks are concatenated in file order, after their stated sizes are
checked (no other meshio format is read: each would be a parser whose counts nobody checked).

Polygons are stored as one integer array ``faces`` of shape (F, K), K the largest polygon
size, shorter polygons padded with -1 at the end (the layout of the ICT model itself).
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .errors import FaceDriveError
from .files import atomic_write
from .limits import check_allocation

__all__ = [
    "Mesh",
    "load_mesh",
    "save_mesh",
    "as_mesh",
    "triangulate",
    "edges",
    "connected_components",
    "vertex_normals",
    "MESH_SUFFIXES",
]

#: File suffixes that :func:`save_mesh` writes (STL triangulates); :func:`load_mesh` also reads .off.
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".vtk", ".vtu")  # meshio writes OFF as triangles only: not offered


@dataclass
class Mesh:
    """A polygon mesh with vertices and polygons in file order.

    Parameters
    ----------
    vertices : (N, 3) float64 array
        Vertex positions.
    faces : (F, K) int64 array
        Polygons as 0-based vertex indices, padded with -1 where a polygon has fewer than K
        corners.
    uv : (T, 2) float64 array, optional
        Texture coordinates (OBJ ``vt``), kept so that a written result keeps its UV layout.
    face_uv : (F, K) int64 array, optional
        Per-corner indices into ``uv``, padded like ``faces``.
    source : str, optional
        Where the mesh came from, used in error messages.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> m = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> m.n_vertices, m.n_faces
    (3, 1)
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None
    face_uv: np.ndarray | None = None
    source: str = field(default="<array>")

    def __post_init__(self) -> None:
        self.vertices, self.faces = _validated_geometry(self.vertices, self.faces, self.source)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def triangles(self) -> np.ndarray:
        """Fan-triangulated polygons, shape (T, 3); see :func:`triangulate`."""
        return triangulate(self.faces)


#: Largest vertex coordinate a mesh may have to be driven by a baseline (the SSLPA driver
#: normalises its mesh and is scale-invariant, tested to 1e100): the baselines' cotangent,
#: area and kernel terms scale as its second to fourth power and are not normalised, and
#: at 1e100 ARAP and the biharmonic solve fail. Reading and writing are exact at any scale.
MAX_COORDINATE = 1e15


def check_drivable_scale(mesh: "Mesh", name: str) -> None:
    """Refuse, naming ``name`` and the mesh's source, a mesh too large in magnitude to drive.

    Examples
    --------
    >>> import numpy as np
    >>> check_drivable_scale(Mesh(np.eye(3) * 1e50, [[0, 1, 2]]), "rbf")
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: rbf: <array>: a vertex coordinate of 1e+50, beyond the 1e+15 ...
    """
    largest = float(np.abs(mesh.vertices).max())
    if largest > MAX_COORDINATE:
        raise FaceDriveError(
            f"{name}: {mesh.source}: a vertex coordinate of {largest:.3g}, beyond the {MAX_COORDINATE:.0e} a mesh "
            "may have to be driven (areas and stiffness terms grow as its square and fourth power and lose every "
            "digit); rescale the mesh"
        )


def _validated_geometry(vertices, faces, source: str) -> tuple[np.ndarray, np.ndarray]:
    vertices = _real_array(vertices, source, "vertices")
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise FaceDriveError(f"{source}: vertices must have shape (N, 3), got {vertices.shape}")
    if vertices.shape[0] == 0:
        raise FaceDriveError(f"{source}: the mesh has no vertices")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise FaceDriveError(
            f"{source}: {int(bad.sum())} vertices have NaN or infinite coordinates "
            f"(first: vertex {first})"
        )
    try:
        faces = np.asarray(faces)
    except (TypeError, ValueError):
        raise FaceDriveError(
            f"{source}: faces must be an (F, K) integer array; pad polygons with fewer corners with -1"
        ) from None
    if faces.size == 0:
        raise FaceDriveError(f"{source}: the mesh has no faces (a face driver needs connectivity)")
    if faces.ndim != 2 or faces.shape[1] < 3:
        raise FaceDriveError(f"{source}: faces must have shape (F, K) with K >= 3, got {faces.shape}")
    if faces.dtype.kind not in "iuf" or (faces.dtype.kind == "f" and not np.all(np.mod(faces, 1) == 0)):
        raise FaceDriveError(f"{source}: face indices must be integers, got {faces.dtype}")
    faces = faces.astype(np.int64)
    n = vertices.shape[0]
    if faces.max() >= n or (faces < -1).any():
        raise FaceDriveError(
            f"{source}: face indices must lie in 0..{n - 1} (-1 pads short polygons), "
            f"found {int(faces.min())}..{int(faces.max())}"
        )
    if (faces[:, :3] < 0).any():
        raise FaceDriveError(f"{source}: every polygon needs at least 3 corners")
    # padding must be trailing: a -1 followed by a real index means a malformed row
    pad = faces < 0
    if (pad[:, :-1] & ~pad[:, 1:]).any():
        raise FaceDriveError(f"{source}: -1 padding must come after a polygon's corners")
    return vertices, faces


def _real_array(values, source: str, what: str) -> np.ndarray:
    """A float64 array of real numbers; strings, booleans, complex and ragged input refused."""
    try:
        array = np.asarray(values)
    except (TypeError, ValueError):
        raise FaceDriveError(f"{source}: {what} must be a numeric array (ragged or mixed input?)") from None
    if array.dtype.kind not in "iuf":  # complex would lose its imaginary part, strings would be parsed
        raise FaceDriveError(f"{source}: {what} must be real numbers, got an array of {array.dtype}")
    return array.astype(np.float64)


def as_mesh(mesh_or_vertices, faces=None, *, name: str = "mesh") -> Mesh:
    """Accept a :class:`Mesh`, or a vertex array together with a faces array.

    Parameters
    ----------
    mesh_or_vertices : Mesh or (N, 3) array
    faces : (F, K) int array, optional
        Required when ``mesh_or_vertices`` is an array.
    name : str
        Used in error messages.
    """
    if isinstance(mesh_or_vertices, Mesh):
        if faces is not None:
            raise FaceDriveError(f"{name}: pass faces only together with a vertex array, not a Mesh")
        return mesh_or_vertices
    if faces is None:
        raise FaceDriveError(
            f"{name}: a vertex array needs its faces (connectivity defines the patches); "
            "pass faces= or a facedrive.Mesh"
        )
    return Mesh(mesh_or_vertices, faces, source=name)


# ----------------------------------------------------------------------------- topology


def triangulate(faces: np.ndarray) -> np.ndarray:
    """Fan-triangulate padded polygons.

    Parameters
    ----------
    faces : (F, K) int array
        Polygons padded with -1.

    Returns
    -------
    (T, 3) int64 array
        Polygon ``[a, b, c, d]`` becomes ``[a, b, c]`` and ``[a, c, d]``, in face order.

    Examples
    --------
    >>> triangulate(np.array([[0, 1, 2, 3], [3, 2, 4, -1]]))
    array([[0, 1, 2],
           [0, 2, 3],
           [3, 2, 4]])
    """
    faces = np.asarray(faces, dtype=np.int64)
    k = faces.shape[1]
    fan = [np.stack([faces[:, 0], faces[:, j], faces[:, j + 1]], axis=1) for j in range(1, k - 1)]
    tris = np.stack(fan, axis=1).reshape(-1, 3)  # face-major order
    return tris[(tris >= 0).all(axis=1)]


def edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected polygon edges, shape (E, 2), each row sorted (i < j).

    Only polygon sides are edges: the diagonal of a quad is not.
    """
    faces = np.asarray(faces, dtype=np.int64)
    nxt = np.roll(faces, -1, axis=1)
    # the side closing a padded polygon runs from its last real corner back to corner 0
    last = faces < 0
    nxt = np.where(np.roll(last, -1, axis=1), faces[:, :1], nxt)
    e = np.stack([faces.ravel(), nxt.ravel()], axis=1)
    e = e[(e >= 0).all(axis=1) & (e[:, 0] != e[:, 1])]
    e.sort(axis=1)
    return np.unique(e, axis=0)


def vertex_normals(shapes, triangles) -> np.ndarray:
    """Area-weighted unit vertex normals of one or many shapes of one triangle mesh.

    Parameters
    ----------
    shapes : (N, 3) or (S, N, 3) array
    triangles : (T, 3) int array

    Returns
    -------
    (N, 3) or (S, N, 3) float64
        Unit normals; (0, 0, 1) where a vertex has no face of non-zero area.

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.mesh import vertex_normals
    >>> vertex_normals(np.eye(3), np.array([[0, 1, 2]])).round(3)[0]
    array([0.577, 0.577, 0.577])
    """
    shapes = np.asarray(shapes, dtype=np.float64)
    single = shapes.ndim == 2
    shapes = shapes[None] if single else shapes
    triangles = np.asarray(triangles, dtype=np.int64)
    s, n, _ = shapes.shape
    a, b, c = (shapes[:, triangles[:, i]] for i in range(3))
    face_normals = np.cross(b - a, c - a)  # (S, T, 3), length = twice the area
    t = len(triangles)
    incidence = sp.csr_matrix((np.ones(3 * t), (triangles.ravel(), np.repeat(np.arange(t), 3))), shape=(n, t))
    summed = (incidence @ face_normals.transpose(1, 0, 2).reshape(t, 3 * s)).reshape(n, s, 3).transpose(1, 0, 2)
    length = np.linalg.norm(summed, axis=2, keepdims=True)
    fallback = np.broadcast_to(np.array([0.0, 0.0, 1.0]), summed.shape)
    normals = np.where(length > 1e-12, summed / np.where(length > 1e-12, length, 1.0), fallback)
    return normals[0] if single else normals


def connected_components(n_vertices: int, faces: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of the polygon graph.

    Returns
    -------
    n_components : int
    labels : (N,) int array
        Component of each vertex; a vertex used by no polygon is its own component.
    """
    e = edges(faces)
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    return sp.csgraph.connected_components(adj, directed=False)


# ----------------------------------------------------------------------------- reading


def load_mesh(path) -> Mesh:
    """Read a polygon mesh, keeping vertex order and polygons exactly as in the file.

    Parameters
    ----------
    path : str or Path
        ``.obj`` (read here, texture coordinates kept), or ``.ply``, ``.off``, ``.stl``,
        ``.vtk`` or ``.vtu`` (read by ``meshio`` once their stated sizes are checked).

    Returns
    -------
    Mesh

    Raises
    ------
    FaceDriveError
        If the file is missing, unreadable, of an unknown format, has no faces, or holds
        non-finite coordinates.

    Examples
    --------
    >>> import facedrive as fd
    >>> mesh = fd.load_mesh(fd.datasets.bundled_obj_path())  # doctest: +SKIP
    """
    path = Path(path)
    if not path.exists():
        raise FaceDriveError(f"{path}: no such file")
    if not path.is_file():
        raise FaceDriveError(f"{path}: not a file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".obj":
            return _read_obj(path)
        return _read_meshio(path)
    except FaceDriveError:
        raise
    except (OSError, UnicodeDecodeError) as exc:
        raise FaceDriveError(f"{path}: cannot read ({exc.__class__.__name__}: {exc})") from None


# the rest of each v, vt or f line (blanks around it removed), in file order
_REST = r"(?:[ \t]+((?:[^\n]*\S)?)[ \t]*|[ \t]*)$"
_V_LINE = re.compile(r"^[ \t]*v" + _REST, re.M)
_VT_LINE = re.compile(r"^[ \t]*vt" + _REST, re.M)
_F_LINE = re.compile(r"^[ \t]*f" + _REST, re.M)
_KEYWORD = re.compile(r"^[ \t]*(v|vt|f)(?![^ \t\n])", re.M)
_THREE_NUMBERS = re.compile(r"^(\S+)[ \t]+(\S+)[ \t]+(\S+)", re.M)
_TWO_NUMBERS = re.compile(r"^(\S+)(?:[ \t]+(\S+))?", re.M)


def _read_obj(path: Path) -> Mesh:
    # Whole-file regular expressions, str methods and numpy do the per-line work in C: no
    # Python loop runs per vertex, corner or face line.
    text = path.read_bytes().decode("utf-8", errors="strict")
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    if "\\" in text:
        text = re.sub(r"\\[ \t]*\n", " ", text)  # a backslash at the end of a line continues it
    if "#" in text:
        text = re.sub(r"#[^\n]*", "", text)  # comments, also at the end of a line
    v_rows = _V_LINE.findall(text)
    if not v_rows:
        raise FaceDriveError(f"{path}: no vertices ('v' lines) found; is this an OBJ file?")
    vertices = _obj_numbers(path, v_rows, _THREE_NUMBERS, "v", "three numbers x y z")
    f_rows = _F_LINE.findall(text)
    if not f_rows:
        raise FaceDriveError(f"{path}: the mesh has no faces ('f' lines); a face driver needs connectivity")
    # numpy holds the face lines as fixed-width text: as many bytes a line as the longest one takes
    _check_face_table(path, len(f_rows), max(map(len, f_rows)) // 2 + 1)
    face_rows = np.array(re.sub(r"[ \t]+", " ", "\n".join(f_rows)).split("\n"), dtype=str)
    n_corners = np.where(np.char.str_len(face_rows) > 0, np.char.count(face_rows, " ") + 1, 0)
    if n_corners.min() < 3:
        raise FaceDriveError(f"{path}: face {int(np.argmax(n_corners < 3)) + 1} has fewer than 3 corners")
    corner_text = " ".join(face_rows)
    vi, ti = _corner_indices(path, corner_text, int(n_corners.sum()))
    vt_rows = _VT_LINE.findall(text)
    face_of_corner = np.repeat(np.arange(len(face_rows)), n_corners)
    v_so_far = t_so_far = None
    if "-" in corner_text:  # relative indices count back from the last element read before the face line
        kinds = np.array(_KEYWORD.findall(text))
        face_line = np.flatnonzero(kinds == "f")[face_of_corner]
        v_so_far = np.cumsum(kinds == "v")[face_line]
        t_so_far = np.cumsum(kinds == "vt")[face_line]
    vi = _resolved(path, vi, v_so_far, len(vertices), "vertex")
    k = int(n_corners.max())
    _check_face_table(path, len(face_rows), k)
    offsets = np.concatenate([[0], np.cumsum(n_corners)[:-1]])
    cols = np.arange(len(vi)) - np.repeat(offsets, n_corners)
    faces = np.full((len(face_rows), k), -1, dtype=np.int64)
    faces[face_of_corner, cols] = vi
    uv = face_uv = None
    if vt_rows and ti is not None:
        uv = _obj_numbers(path, vt_rows, _TWO_NUMBERS, "vt", "two numbers u v")
        ti = np.where(ti < 0, (t_so_far if t_so_far is not None else 0) + ti, ti - 1)
        if ti.min() < 0 or ti.max() >= len(uv):
            uv = None  # broken UV references: keep the geometry, drop the UVs
        else:
            face_uv = np.full_like(faces, -1)
            face_uv[face_of_corner, cols] = ti
    return Mesh(vertices, faces, uv, face_uv, source=str(path))


def _check_face_table(path: Path, n_faces: int, most_corners: int) -> None:
    """Refuse a mesh whose padded (faces x most corners) table would not fit the read budget."""
    check_allocation(float(n_faces) * most_corners * 8 * 2, str(path),  # the vertex and the texture table
                     f"{n_faces} faces padded to its largest polygon of {most_corners} corners")


def _corner_indices(path: Path, corner_text: str, n_corners: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertex and texture indices of the space-separated corners ``v``, ``v/vt``, ``v//vn``, ``v/vt/vn``.

    Returns the vertex indices and the texture indices (None unless every corner has one),
    both as written (1-based, or negative for relative).
    """
    tokens = np.array(corner_text.split(" "), dtype=str)
    slashes = np.char.count(tokens, "/")
    malformed = f"{path}: a face corner is not an index of the form v, v/vt, v//vn or v/vt/vn"
    if slashes.max() > 2:
        raise FaceDriveError(malformed)
    # "v//vn" has no texture index: write it as 0 (an index OBJ never uses), then split at
    # every slash; a token yields at most slashes + 1 numbers, so the total matches only if
    # every token is well formed
    numbers = corner_text.replace("//", "/0/").replace("/", " ").split()
    try:
        values = np.array(numbers, dtype=np.int64)
    except OverflowError:
        raise FaceDriveError(f"{path}: a face index is too large") from None
    except ValueError:
        raise FaceDriveError(malformed) from None
    per_token = slashes + 1
    if len(values) != int(per_token.sum()) or len(tokens) != n_corners:
        raise FaceDriveError(malformed)
    first = np.concatenate([[0], np.cumsum(per_token)[:-1]])
    vi = values[first]
    if (slashes == 0).any():
        return vi, None
    ti = values[first + 1]
    return vi, (None if (ti == 0).any() else ti)


def _integers(path: Path, texts) -> np.ndarray:
    try:
        return np.array(texts, dtype=np.int64)
    except (ValueError, OverflowError):
        raise FaceDriveError(f"{path}: a face index is too large") from None


def _resolved(path: Path, index: np.ndarray, so_far: np.ndarray | None, total: int, what: str) -> np.ndarray:
    if (index == 0).any():
        raise FaceDriveError(f"{path}: a face refers to {what} 0 (OBJ indices start at 1)")
    resolved = np.where(index < 0, (so_far if so_far is not None else 0) + index, index - 1)
    if resolved.min() < 0 or resolved.max() >= total:
        raise FaceDriveError(f"{path}: a face refers to a {what} outside 1..{total}")
    return resolved


def _obj_numbers(path: Path, rows: list[str], pattern, keyword: str, fields: str) -> np.ndarray:
    found = pattern.findall("\n".join(rows))
    if len(found) != len(rows):
        raise FaceDriveError(f"{path}: {keyword} line {_first_bad_row(rows, pattern)}: must hold {fields}")
    if keyword == "vt":
        found = [(u, v or "0") for u, v in found]  # a 1-D texture coordinate has v = 0
    try:
        values = np.array(found, dtype=np.float64)
    except ValueError:
        line = _first_bad_row(rows, pattern, numeric=True)
        raise FaceDriveError(f"{path}: {keyword} line {line}: must hold {fields}") from None
    return values.reshape(-1, 3 if keyword == "v" else 2)


def _first_bad_row(rows: list[str], pattern, numeric: bool = False) -> int:
    # the error path only: find the row to name (1-based among the lines of its kind)
    for number, row in enumerate(rows, start=1):
        match = pattern.match(row)
        if match is None:
            return number
        if numeric:
            try:
                [float(x) for x in match.groups() if x]
            except ValueError:
                return number
    return 1


#: Formats read through meshio: only those whose stated sizes are checked first (:func:`_check_stated_counts`).
MESHIO_READ_SUFFIXES = (".ply", ".off", ".stl", ".vtk", ".vtu")


def _read_meshio(path: Path) -> Mesh:
    import meshio
    import meshio.off
    import meshio.ply
    import meshio.stl
    import meshio.vtk
    import meshio.vtu

    suffix = path.suffix.lower()
    readers = {".ply": meshio.ply.read, ".off": meshio.off.read, ".stl": meshio.stl.read, ".vtk": meshio.vtk.read,
               ".vtu": meshio.vtu.read}
    if suffix not in readers:
        raise FaceDriveError(f"{path}: unknown mesh format '{path.suffix}' (facedrive reads .obj, "
                             f"{', '.join(MESHIO_READ_SUFFIXES[:-1])} and {MESHIO_READ_SUFFIXES[-1]})")
    _check_stated_counts(path)
    try:  # the format's own reader: meshio.read prints its errors and calls sys.exit
        with warnings.catch_warnings():  # e.g. STL's 32-bit count test overflows on every text file
            warnings.simplefilter("ignore", RuntimeWarning)
            m = readers[suffix](str(path))
    except meshio.ReadError as exc:
        raise FaceDriveError(f"{path}: unknown or unreadable mesh format ({exc})") from None
    except Exception as exc:  # meshio raises many types on corrupt files
        raise FaceDriveError(f"{path}: cannot read mesh ({exc.__class__.__name__}: {exc})") from None
    blocks = [c.data for c in m.cells if c.type in ("triangle", "quad", "polygon") or c.type.startswith("polygon")]
    blocks = [np.asarray(b, dtype=np.int64) for b in blocks if len(b)]
    if not blocks:
        raise FaceDriveError(f"{path}: the mesh has no polygon faces; a face driver needs connectivity")
    k = max(b.shape[1] for b in blocks)
    _check_face_table(path, sum(len(b) for b in blocks), k)
    faces = np.concatenate([np.pad(b, ((0, 0), (0, k - b.shape[1])), constant_values=-1) for b in blocks])
    points = np.asarray(m.points, dtype=np.float64)
    if points.shape[1] == 2:
        points = np.pad(points, ((0, 0), (0, 1)))
    return Mesh(points, faces, source=str(path))


_PLY_SCALAR_BYTES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2,
                     "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
                     "double": 8, "float64": 8}


def _check_stated_counts(path: Path) -> None:
    """Refuse a PLY or OFF file whose header states more elements than the file can hold, before meshio allocates.

    Each element needs at least its smallest encoding in the file: in binary PLY its scalar
    properties' bytes (a list at least its count), in text two bytes per number. The stated
    counts must fit the file's real size, and what they would decode to the read budget.
    """
    size = path.stat().st_size
    with open(path, "rb") as handle:
        head = handle.read(65536)
    where = str(path)
    elements: list[tuple[str, float, int, int]] = []  # name, count, least bytes each, numbers each
    if head.startswith(b"ply"):
        end = head.find(b"end_header")
        if end < 0:
            return  # meshio refuses it
        lines = head[:end].decode("ascii", errors="replace").splitlines()
        binary = any(line.startswith("format binary") for line in lines)
        for line in lines:
            words = line.split()
            if words[:1] == ["element"] and len(words) >= 3 and words[2].isdigit():
                elements.append([words[1], float(words[2]), 0, 0])
            elif words[:1] == ["property"] and elements and len(words) >= 3:
                element = elements[-1]
                element[3] += 1
                if words[1] == "list":
                    element[2] += _PLY_SCALAR_BYTES.get(words[2], 1) if binary else 2
                else:
                    element[2] += _PLY_SCALAR_BYTES.get(words[1], 1) if binary else 2
        body = size - end
    elif head[:3] in (b"OFF", b"COF", b"NOF") or head[:4] == b"4OFF":
        numbers = re.sub(rb"#[^\n]*", b"", head).split()[1:3]
        if len(numbers) < 2 or not all(n.isdigit() for n in numbers):
            return
        elements = [["vertex", float(numbers[0]), 6, 3], ["face", float(numbers[1]), 8, 4]]
        body = size
    elif path.suffix.lower() == ".stl":
        # no count can outgrow the file (meshio reads a binary count only when it matches the size exactly):
        # at least 50 bytes a triangle (binary), decoded to its points, their unique copy and the corners
        if size >= 84:
            count = int.from_bytes(head[80:84], "little")
            # meshio compares 84 + 50 count with the size in 32 bits: a count that wraps would be believed
            if (84 + 50 * count) % 2**32 == size and 84 + 50 * count != size:
                raise FaceDriveError(f"{where}: the header states {count} triangles, more than the file's {size} "
                                     "bytes can hold")
        check_allocation(size / 50 * 9 * 8 * 3, where, f"the triangles of its {size} bytes")
        return
    elif path.suffix.lower() == ".vtk":
        _check_vtk_counts(path, size)
        return
    elif path.suffix.lower() == ".vtu":
        _check_vtu_sizes(path, size)
        return
    else:
        return
    least = sum(count * each for _, count, each, _ in elements)
    if least > body:
        stated = ", ".join(f"{count:.0f} {name}" for name, count, _, _ in elements)
        raise FaceDriveError(f"{where}: the header states {stated} elements, more than the file's {size} bytes can hold")
    check_allocation(sum(count * max(numbers, 1) * 8 for _, count, _, numbers in elements), where,
                     "the elements its header states")


_VTK_BYTES = {"bit": 0.125, "unsigned_char": 1, "char": 1, "unsigned_short": 2, "short": 2, "unsigned_int": 4,
              "int": 4, "unsigned_long": 8, "long": 8, "float": 4, "double": 8, "vtktypeint64": 8,
              "vtktypeuint64": 8, "vtkidtype": 8}
_VTK_LINE = re.compile(rb"^[ \t]*([A-Za-z_]+)[ \t]+([^\r\n]*?)[ \t]*\r?$", re.M)


def _vtk_number(word: bytes) -> float:
    return float(word) if word.isdigit() else 0.0


def _check_vtk_counts(path: Path, size: int) -> None:
    """Refuse a legacy VTK file whose counts state more numbers than its bytes hold, or than the budget.

    Every section that reads a counted run of numbers (``POINTS n``, ``CELLS n size``,
    ``CELL_TYPES n``, ``*_COORDINATES n``, the attributes of ``POINT_DATA n`` / ``CELL_DATA n``
    and each ``FIELD`` array's ``name components tuples type`` line) needs at least two bytes a
    number in ASCII, its type's size in binary; ``DIMENSIONS`` generates its points, so only
    the budget bounds it.
    """
    where = str(path)
    with open(path, "rb") as handle:
        head = handle.read(4096).split(b"\n", 3)
    binary = len(head) > 2 and head[2].strip().upper() == b"BINARY"
    with open(path, "rb") as handle:
        text = handle.read()
    stated, least, generated, per_item = [], 0.0, 0.0, 0.0
    for name, rest in _VTK_LINE.findall(text):
        keyword, words = name.upper(), rest.split()
        type_bytes = _VTK_BYTES.get(words[-1].decode("ascii", "replace").lower(), 1) if words else 1
        count = 0.0
        if keyword == b"POINTS" and words:
            count = 3 * _vtk_number(words[0])
        elif keyword in (b"CELLS", b"POLYGONS", b"TRIANGLE_STRIPS", b"LINES", b"VERTICES") and len(words) >= 2:
            count, type_bytes = max(_vtk_number(words[0]), _vtk_number(words[1])), 4
        elif keyword in (b"CELL_TYPES", b"X_COORDINATES", b"Y_COORDINATES", b"Z_COORDINATES") and words:
            count = _vtk_number(words[0])
            type_bytes = 4 if keyword == b"CELL_TYPES" else type_bytes
        elif keyword in (b"POINT_DATA", b"CELL_DATA") and words:
            per_item = _vtk_number(words[0])
        elif keyword == b"SCALARS" and len(words) >= 2:
            count = per_item * (_vtk_number(words[2]) if len(words) >= 3 else 1)
            type_bytes = _VTK_BYTES.get(words[1].decode("ascii", "replace").lower(), 1)
        elif keyword in (b"VECTORS", b"NORMALS"):
            count = 3 * per_item
        elif keyword == b"TENSORS":
            count = 9 * per_item
        elif keyword in (b"TEXTURE_COORDINATES", b"COLOR_SCALARS") and len(words) >= 2:
            count = per_item * _vtk_number(words[1])
        elif keyword == b"LOOKUP_TABLE" and len(words) >= 2:
            count = 4 * _vtk_number(words[1])
        elif keyword == b"DIMENSIONS" and len(words) >= 3:
            generated += math.prod(_vtk_number(w) + 1 for w in words[:3]) * 3
        elif len(words) == 3 and words[2].decode("ascii", "replace").lower() in _VTK_BYTES:  # a FIELD array
            count = _vtk_number(words[0]) * _vtk_number(words[1])
        if count:
            stated.append((count, f"{name.decode()} {rest.decode('ascii', 'replace')}"))
            least += count * (type_bytes if binary else 2)
            generated += count
    if least > size:
        largest = "; ".join(line for _, line in sorted(stated, key=lambda item: -item[0])[:2])
        raise FaceDriveError(f"{where}: its counts ({largest}) state more numbers than the file's "
                             f"{size} bytes can hold")
    check_allocation(generated * 8 * 2, where, "the numbers its counts state")


def _check_vtu_sizes(path: Path, size: int) -> None:
    """Refuse a VTU file whose stated or inflated sizes exceed the read budget, before meshio inflates it.

    The piece's ``NumberOfPoints`` and ``NumberOfCells`` are checked against the budget. A
    compressed data array states each block's size in its header; every block is inflated
    here, a slice at a time and thrown away, and refused as soon as it holds more than its
    header states or the arrays together more than the budget (a ZIP bomb is never
    inflated whole).
    """
    import base64
    import binascii
    import lzma
    import xml.etree.ElementTree as ET
    import zlib

    where = str(path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise FaceDriveError(f"{where}: not a readable VTU file ({exc})") from None
    for piece in root.iter("Piece"):
        n_points = _vtk_number(piece.get("NumberOfPoints", "0").encode())
        n_cells = _vtk_number(piece.get("NumberOfCells", "0").encode())
        check_allocation((n_points * 3 + n_cells * 10) * 8, where,
                         f"a piece of {piece.get('NumberOfPoints')} points and {piece.get('NumberOfCells')} cells")
    compressor = root.get("compressor")
    if compressor is None:
        return  # every number is in the file's own bytes
    header = np.dtype(np.uint64 if root.get("header_type") == "UInt64" else np.uint32).newbyteorder(
        ">" if root.get("byte_order") == "BigEndian" else "<")
    appended = root.find("AppendedData")
    appended_text = (appended.text or "").strip()[1:] if appended is not None else ""
    stated_total = 0.0
    for array in root.iter("DataArray"):
        fmt = array.get("format", "ascii")
        if fmt == "binary":
            data = (array.text or "").strip()
        elif fmt == "appended":
            data = appended_text[int(_vtk_number(array.get("offset", "0").encode())):]
        else:
            continue
        try:
            first = np.frombuffer(base64.b64decode(data[:_b64_chars(header.itemsize)])[:header.itemsize], header)
            n_blocks = int(first[0]) if len(first) else 0
            check_allocation(float(n_blocks) * 8, where, f"a data array of {n_blocks} compressed blocks")
            n_header = _b64_chars((3 + n_blocks) * header.itemsize)
            stated = np.frombuffer(base64.b64decode(data[:n_header])[:(3 + n_blocks) * header.itemsize], header)
            if len(stated) < 3 + n_blocks:
                raise FaceDriveError(f"{where}: a data array's compression header is cut short")
            block, last, sizes = int(stated[1]), int(stated[2]) or int(stated[1]), stated[3:].astype(np.int64)
            stated_total += float(block) * max(n_blocks - 1, 0) + (last if n_blocks else 0)
            check_allocation(stated_total, where, "the sizes its compressed data arrays state")
            blob = base64.b64decode(data[n_header:n_header + _b64_chars(int(sizes.sum()))])
        except FaceDriveError:
            raise
        except (binascii.Error, ValueError) as exc:
            raise FaceDriveError(f"{where}: not a readable VTU file ({exc})") from None
        offsets = np.concatenate([[0], np.cumsum(sizes)])
        for k in range(n_blocks):  # a loop over compressed blocks, each inflated a slice at a time
            allowed = last if k == n_blocks - 1 else block
            inflater = zlib.decompressobj() if compressor == "vtkZLibDataCompressor" else lzma.LZMADecompressor()
            try:
                held = _inflated_size(inflater, blob[offsets[k]:offsets[k + 1]], allowed)
            except (zlib.error, lzma.LZMAError) as exc:
                raise FaceDriveError(f"{where}: a compressed data block is corrupt ({exc})") from None
            if held > allowed:
                raise FaceDriveError(f"{where}: a compressed data block inflates to more than the {allowed} bytes "
                                     "its header states")


def _inflated_size(inflater, data: bytes, limit: int) -> int:
    """Bytes ``data`` inflates to, counted a slice at a time and no further than ``limit`` + 1 MiB."""
    held = len(inflater.decompress(data, 1 << 20))
    while held <= limit:
        if hasattr(inflater, "unconsumed_tail"):  # zlib keeps the input it has not inflated yet
            if not inflater.unconsumed_tail:
                break
            piece = inflater.decompress(inflater.unconsumed_tail, 1 << 20)
        else:  # lzma keeps it inside
            if inflater.eof or inflater.needs_input:
                break
            piece = inflater.decompress(b"", 1 << 20)
        if not piece:
            break
        held += len(piece)
    return held


def _b64_chars(n_bytes: int) -> int:
    """Base64 characters that encode ``n_bytes`` bytes."""
    return -(-n_bytes // 3) * 4


# ----------------------------------------------------------------------------- writing


def obj_text(vertices: np.ndarray, faces: np.ndarray, uv=None, face_uv=None, header: str = "") -> str:
    """The OBJ text of a mesh: ``v`` lines, optional ``vt`` lines, then ``f`` lines in order.

    Numbers are written in the shortest form that reads back to the same value (see
    :func:`obj_vertex_block`), so a mesh round-trips exactly at any scale.
    """
    out = [f"# {header}\n" if header else "", obj_vertex_block(vertices)]
    if uv is not None and face_uv is not None:
        out.append(obj_uv_block(uv))
    out.append(obj_face_block(faces, face_uv if uv is not None else None))
    return "".join(out)


def obj_vertex_block(vertices: np.ndarray) -> str:
    """The ``v`` lines of an OBJ file, every number in its shortest round-trip form.

    float64 data is written with Python's ``repr`` (the shortest string that parses back
    to the same double), float32 data with ``%.9g`` (enough digits for any float32), so
    ``1e-12`` stays ``1e-12`` and nothing is rounded to a fixed number of decimals.

    Parameters
    ----------
    vertices : (N, 3) float array

    Examples
    --------
    >>> obj_vertex_block(np.array([[0.1, 1e-12, -3.0]]))
    'v 0.1 1e-12 -3.0\\n'
    """
    return _number_lines("v", vertices, 3)


def obj_uv_block(uv: np.ndarray) -> str:
    """The ``vt`` lines of an OBJ file, numbers as in :func:`obj_vertex_block`.

    Examples
    --------
    >>> obj_uv_block(np.array([[0.25, 0.5]]))
    'vt 0.25 0.5\\n'
    """
    return _number_lines("vt", uv, 2)


def _number_lines(keyword: str, values, width: int) -> str:
    # one C-level format call for all rows: fast enough for per-frame OBJ sequences
    values = np.asarray(values)
    if values.dtype == np.float32:
        number, flat = "%.9g", values.astype(np.float64).ravel().tolist()
    else:
        number, flat = "%r", np.asarray(values, dtype=np.float64).ravel().tolist()
    return ((keyword + f" {number}" * width + "\n") * (len(flat) // width)) % tuple(flat)


def obj_face_block(faces: np.ndarray, face_uv: np.ndarray | None = None) -> str:
    """The ``f`` lines of an OBJ file (1-based, ``v/vt`` where UVs are given)."""
    faces = np.asarray(faces, dtype=np.int64)
    lines = []
    # group polygons by corner count so each group is formatted in one call, then restore order
    n_corners = (faces >= 0).sum(axis=1)
    order_text = np.empty(len(faces), dtype=object)
    for k in np.unique(n_corners):
        rows = np.flatnonzero(n_corners == k)
        f = faces[rows, :k] + 1
        if face_uv is not None:
            t = face_uv[rows, :k] + 1
            pair = np.stack([f, t], axis=2).reshape(len(rows), -1)
            fmt = "f" + " %d/%d" * k + "\n"
            block = (fmt * len(rows)) % tuple(pair.ravel())
        else:
            fmt = "f" + " %d" * k + "\n"
            block = (fmt * len(rows)) % tuple(f.ravel())
        order_text[rows] = block.splitlines(keepends=True)
    lines.extend(order_text.tolist())
    return "".join(lines)


def save_mesh(path, mesh: Mesh, vertices: np.ndarray | None = None) -> None:
    """Write a mesh in the format of ``path``'s suffix, atomically.

    Parameters
    ----------
    path : str or Path
        Output file; ``.obj`` keeps polygons and texture coordinates, ``.ply`` and the other
        ``meshio`` formats keep polygons.
    mesh : Mesh
        Supplies polygons (and UVs).
    vertices : (N, 3) array, optional
        Vertex positions to write in place of ``mesh.vertices`` (the driven result).

    Raises
    ------
    FaceDriveError
        On an unknown suffix, a missing output folder, a folder given as ``path``, or NaN or
        infinite vertices; nothing is written then.

    Examples
    --------
    >>> import tempfile, pathlib, numpy as np, facedrive as fd
    >>> mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "tiny.obj"
    >>> fd.save_mesh(path, mesh, mesh.vertices * 1e-12)
    >>> bool((fd.load_mesh(path).vertices == mesh.vertices * 1e-12).all())
    True
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise FaceDriveError(
            f"{path}: unknown output mesh format '{suffix or '(none)'}'; use one of {', '.join(MESH_SUFFIXES)}"
        )
    if path.is_dir():
        raise FaceDriveError(f"{path}: is a folder; give a mesh file name such as {path / 'result.obj'}")
    verts = mesh.vertices if vertices is None else _real_array(vertices, str(path), "vertices")
    if verts.shape != mesh.vertices.shape:
        raise FaceDriveError(f"{path}: vertices have shape {verts.shape}, expected {mesh.vertices.shape}")
    bad = ~np.isfinite(verts).all(axis=1)
    if bad.any():  # never write nan/inf: no mesh tool reads them back
        raise FaceDriveError(
            f"{path}: refusing to write {int(bad.sum())} vertices with NaN or infinite coordinates "
            f"(first: vertex {int(np.flatnonzero(bad)[0])})"
        )
    if suffix == ".obj":
        text = obj_text(verts, mesh.faces, mesh.uv, mesh.face_uv, header="written by facedrive")
        atomic_write(path, lambda tmp: tmp.write_text(text))
        return
    import meshio

    cells = _cell_blocks(mesh.faces)
    if suffix == ".stl":
        cells = [("triangle", mesh.triangles())]
    cells = [(name, block.astype(np.int32)) for name, block in cells]
    m = meshio.Mesh(verts, cells)
    fmt = {".ply": "ply", ".stl": "stl", ".vtk": "vtk", ".vtu": "vtu"}[suffix]
    atomic_write(path, lambda tmp: meshio.write(str(tmp), m, file_format=fmt))


def _cell_blocks(faces: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """Consecutive runs of equal polygon size as meshio cell blocks, in face order."""
    n_corners = (faces >= 0).sum(axis=1)
    breaks = np.flatnonzero(np.diff(n_corners)) + 1
    starts = np.concatenate([[0], breaks])
    ends = np.concatenate([breaks, [len(faces)]])
    names = {3: "triangle", 4: "quad"}
    blocks = []
    for s, e in zip(starts, ends, strict=True):
        k = int(n_corners[s])
        blocks.append((names.get(k, "polygon"), faces[s:e, :k]))
    return blocks
