"""Stage 1 of the pipeline: the mesh in and out, with file order kept exactly.

A face driver must hand back the animator's own mesh: the same vertices in the same order
and the same polygons (quads stay quads), so that UVs, skin weights and blendshape targets
made for the source still fit the result. The two general mesh libraries do not keep that
for real face OBJ files: on the ICT-FaceKit OBJ, ``trimesh`` splits vertices along UV
seams (26,719 become 257,701) and triangulates the quads, and ``meshio`` refuses the file
because it holds more texture coordinates than vertices. OBJ is therefore read and written
here (vectorised with numpy, texture coordinates kept); every other format (PLY, OFF, STL,
VTK, ...) goes through ``meshio``, whose cell blocks are concatenated in file order.

Polygons are stored as one integer array ``faces`` of shape (F, K), K the largest polygon
size, shorter polygons padded with -1 at the end (the layout of the ICT model itself).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .errors import FaceDriveError
from .files import atomic_write

__all__ = [
    "Mesh",
    "load_mesh",
    "save_mesh",
    "as_mesh",
    "triangulate",
    "edges",
    "connected_components",
    "MESH_SUFFIXES",
]

#: File suffixes that :func:`save_mesh` writes (STL triangulates); :func:`load_mesh` also reads what meshio reads.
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

    def with_vertices(self, vertices: np.ndarray) -> "Mesh":
        """Return the same mesh (polygons, UVs) with new vertex positions of shape (N, 3)."""
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != self.vertices.shape:
            raise FaceDriveError(
                f"new vertices have shape {vertices.shape}, expected {self.vertices.shape}"
            )
        return Mesh(vertices, self.faces, self.uv, self.face_uv, self.source)

    def triangles(self) -> np.ndarray:
        """Fan-triangulated polygons, shape (T, 3); see :func:`triangulate`."""
        return triangulate(self.faces)


def _validated_geometry(vertices, faces, source: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        vertices = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FaceDriveError(f"{source}: vertices are not numeric ({exc})") from None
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
    faces = np.asarray(faces)
    if faces.size == 0:
        raise FaceDriveError(f"{source}: the mesh has no faces (a face driver needs connectivity)")
    if faces.ndim != 2 or faces.shape[1] < 3:
        raise FaceDriveError(f"{source}: faces must have shape (F, K) with K >= 3, got {faces.shape}")
    if not np.issubdtype(faces.dtype, np.integer):
        if not np.all(np.mod(faces, 1) == 0):
            raise FaceDriveError(f"{source}: face indices must be integers")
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
        ``.obj`` (read here, texture coordinates kept) or any format ``meshio`` reads
        (``.ply``, ``.off``, ``.stl``, ``.vtk``, ...).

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


def _read_obj(path: Path) -> Mesh:
    text = path.read_bytes().decode("utf-8", errors="strict")
    vertex_rows, uv_rows, face_rows = [], [], []
    for line in text.splitlines():
        if line.startswith("v "):
            vertex_rows.append(line)
        elif line.startswith("f "):
            face_rows.append(line)
        elif line.startswith("vt "):
            uv_rows.append(line)
    if not vertex_rows:
        raise FaceDriveError(f"{path}: no vertices ('v' lines) found; is this an OBJ file?")
    try:
        vertices = np.array([r.split()[1:4] for r in vertex_rows], dtype=np.float64)
    except ValueError:
        raise FaceDriveError(f"{path}: a 'v' line does not hold three numbers") from None
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise FaceDriveError(f"{path}: every 'v' line must hold x y z")
    if not face_rows:
        raise FaceDriveError(f"{path}: the mesh has no faces ('f' lines); a face driver needs connectivity")
    corners = [r.split()[1:] for r in face_rows]
    k = max(len(c) for c in corners)
    n_corners = np.array([len(c) for c in corners])
    if n_corners.min() < 3:
        raise FaceDriveError(f"{path}: face {int(np.argmin(n_corners))} has fewer than 3 corners")
    flat = [tok for c in corners for tok in c]
    parts = [tok.split("/") for tok in flat]
    try:
        vi = np.array([p[0] for p in parts], dtype=np.int64)
        has_uv = bool(uv_rows) and all(len(p) > 1 and p[1] for p in parts)
        ti = np.array([p[1] for p in parts], dtype=np.int64) if has_uv else None
    except ValueError:
        raise FaceDriveError(f"{path}: a face corner is not an integer index") from None
    n = len(vertices)
    vi = np.where(vi < 0, n + vi, vi - 1)  # OBJ is 1-based; negative indices count back
    offsets = np.concatenate([[0], np.cumsum(n_corners)[:-1]])
    rows = np.repeat(np.arange(len(corners)), n_corners)
    cols = np.arange(len(flat)) - np.repeat(offsets, n_corners)
    faces = np.full((len(corners), k), -1, dtype=np.int64)
    faces[rows, cols] = vi
    uv = face_uv = None
    if has_uv:
        try:
            uv = np.array([r.split()[1:3] for r in uv_rows], dtype=np.float64)
        except ValueError:
            raise FaceDriveError(f"{path}: a 'vt' line does not hold two numbers") from None
        ti = np.where(ti < 0, len(uv) + ti, ti - 1)
        if ti.min() < 0 or ti.max() >= len(uv):
            uv = face_uv = None  # broken UV references: keep the geometry, drop the UVs
        else:
            face_uv = np.full_like(faces, -1)
            face_uv[rows, cols] = ti
    if vi.min() < 0 or vi.max() >= n:
        raise FaceDriveError(f"{path}: a face refers to a vertex outside 1..{n}")
    return Mesh(vertices, faces, uv, face_uv, source=str(path))


def _read_meshio(path: Path) -> Mesh:
    import meshio

    try:
        m = meshio.read(str(path))
    except meshio.ReadError as exc:
        raise FaceDriveError(f"{path}: unknown or unreadable mesh format ({exc})") from None
    except Exception as exc:  # meshio raises many types on corrupt files
        raise FaceDriveError(f"{path}: cannot read mesh ({exc.__class__.__name__}: {exc})") from None
    blocks = [c.data for c in m.cells if c.type in ("triangle", "quad", "polygon") or c.type.startswith("polygon")]
    blocks = [np.asarray(b, dtype=np.int64) for b in blocks if len(b)]
    if not blocks:
        raise FaceDriveError(f"{path}: the mesh has no polygon faces; a face driver needs connectivity")
    k = max(b.shape[1] for b in blocks)
    faces = np.concatenate([np.pad(b, ((0, 0), (0, k - b.shape[1])), constant_values=-1) for b in blocks])
    points = np.asarray(m.points, dtype=np.float64)
    if points.shape[1] == 2:
        points = np.pad(points, ((0, 0), (0, 1)))
    return Mesh(points, faces, source=str(path))


# ----------------------------------------------------------------------------- writing


def obj_text(vertices: np.ndarray, faces: np.ndarray, uv=None, face_uv=None, header: str = "") -> str:
    """The OBJ text of a mesh: ``v`` lines, optional ``vt`` lines, then ``f`` lines in order."""
    out = [f"# {header}\n" if header else "", _vertex_block(vertices)]
    if uv is not None and face_uv is not None:
        out.append(("vt %.6f %.6f\n" * len(uv)) % tuple(np.asarray(uv, dtype=np.float64).ravel()))
    out.append(obj_face_block(faces, face_uv if uv is not None else None))
    return "".join(out)


def _vertex_block(vertices: np.ndarray) -> str:
    # one C-level format call for all vertices: fast enough for per-frame OBJ sequences
    v = np.asarray(vertices, dtype=np.float64)
    return ("v %.6f %.6f %.6f\n" * len(v)) % tuple(v.ravel())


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
        On an unknown suffix or a missing output folder; nothing is written then.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise FaceDriveError(
            f"{path}: unknown output mesh format '{suffix or '(none)'}'; use one of {', '.join(MESH_SUFFIXES)}"
        )
    verts = mesh.vertices if vertices is None else np.asarray(vertices, dtype=np.float64)
    if verts.shape != mesh.vertices.shape:
        raise FaceDriveError(f"{path}: vertices have shape {verts.shape}, expected {mesh.vertices.shape}")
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
    for s, e in zip(starts, ends):
        k = int(n_corners[s])
        blocks.append((names.get(k, "polygon"), faces[s:e, :k]))
    return blocks
