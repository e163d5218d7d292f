"""OBJ in and out: every index form, relative indices, legal whitespace, exact round trips at any scale.

Plus hypothesis fuzzing: arbitrary OBJ-like text loads as a valid mesh or raises a one-line
``FaceDriveError`` naming the file; arbitrary valid meshes round-trip bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import facedrive as fd
from facedrive.export import write_obj_sequence

from tests.helpers import quad_grid

FUZZ = settings(max_examples=150, derandomize=True, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvn 0 0 1\n"
FORMS = {
    "v": "f 1 2 3\nf 2 4 3\n",
    "v/vt": "f 1/1 2/2 3/3\nf 2/2 4/4 3/3\n",
    "v//vn": "f 1//1 2//1 3//1\nf 2//1 4//1 3//1\n",
    "v/vt/vn": "f 1/1/1 2/2/1 3/3/1\nf 2/2/1 4/4/1 3/3/1\n",
    "negative": "f -4/-4 -3/-3 -2/-2\nf -3/-3 -1/-1 -2/-2\n",
    "mixed signs": "f 1/-4 -3/2 3/-2/1\nf -3//1 4//1 -2//1\n",
}


def _load(tmp_path, text, name="m.obj"):
    path = tmp_path / name
    path.write_bytes(text.encode())
    return fd.load_mesh(path)


@pytest.mark.parametrize("form", list(FORMS))
def test_every_face_index_form(tmp_path, form):
    mesh = _load(tmp_path, TRIANGLE + FORMS[form])
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [1, 3, 2]])
    if form in ("v/vt", "v/vt/vn", "negative"):
        np.testing.assert_array_equal(mesh.face_uv, [[0, 1, 2], [1, 3, 2]])
    elif form in ("v", "v//vn"):
        assert mesh.uv is None


def test_relative_indices_count_back_from_the_vertices_read_so_far(tmp_path):
    text = ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf -3/-3 -2/-2 -1/-1\n"
            "v 5 5 5\nv 6 5 5\nv 5 6 5\nvt 0.5 0.5\nvt 1 0.5\nvt 0.5 1\nf -3/-3 -2/-2 -1/-1\n")
    mesh = _load(tmp_path, text)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [3, 4, 5]])
    np.testing.assert_array_equal(mesh.face_uv, [[0, 1, 2], [3, 4, 5]])


@pytest.mark.parametrize("layout", ["tabs", "indented", "crlf", "continuation", "comments", "cr"])
def test_legal_whitespace_and_line_forms(tmp_path, layout):
    plain = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 4 3\n"
    text = {
        "tabs": plain.replace(" ", "\t"),
        "indented": "".join("  \t" + line + "\n" for line in plain.splitlines()),
        "crlf": plain.replace("\n", "\r\n"),
        "continuation": plain.replace("f 1 2 4 3", "f 1 2 \\\n 4 3").replace("v 1 1 0", "v 1 \\\r\n1 0"),
        "comments": "# a head\n" + plain.replace("\nf", " # fourth\nf"),
        "cr": plain.replace("\n", "\r"),
    }[layout]
    mesh = _load(tmp_path, text)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 3, 2]])
    np.testing.assert_array_equal(mesh.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])


@pytest.mark.parametrize("text, message", [
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", "face corner"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/2/3/4 2 3\n", "face corner"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "start at 1"),
    ("v 0 0 0\nv 1 0 0\nf -3 -2 -1\nv 0 1 0\n", "outside"),  # relative to the 2 read so far
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n", "too large"),
    ("v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "three numbers"),
    ("v 1e999 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "infinite"),
    ("vt 0 0\n", "no vertices"),
])
def test_bad_obj_text_is_refused_with_the_file_named(tmp_path, text, message):
    with pytest.raises(fd.FaceDriveError, match=message) as info:
        _load(tmp_path, text)
    assert str(tmp_path / "m.obj") in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("scale", [1e-300, 1e-12, 1e-8, 1e-4, 1.0, 1e4, 1e8, 1e12, 1e300])
@pytest.mark.parametrize("suffix", [".obj", ".ply"])
def test_round_trip_is_exact_at_every_scale(tmp_path, scale, suffix):
    mesh = quad_grid(6, 5)
    vertices = mesh.vertices * scale + scale * np.pi
    path = tmp_path / f"scaled{suffix}"
    fd.save_mesh(path, mesh, vertices)
    back = fd.load_mesh(path)
    np.testing.assert_array_equal(back.vertices, vertices)
    np.testing.assert_array_equal(back.faces, mesh.faces)


def test_texture_coordinates_and_frame_folders_round_trip_exactly(tmp_path):
    mesh = _load(tmp_path, TRIANGLE + FORMS["v/vt"])
    uv = np.array([[1 / 3, 2 / 7], [1e-9, 0.1], [0.3, 1 - 1e-12], [np.pi / 4, np.e / 3]])
    textured = fd.Mesh(mesh.vertices, mesh.faces, uv, mesh.face_uv)
    frames = np.stack([mesh.vertices * s + 1 / 3 for s in (1e-12, 1.0, 1e12)])
    files = write_obj_sequence(tmp_path / "seq", textured, frames)
    for path, expected in zip(files, frames, strict=True):
        back = fd.load_mesh(path)
        np.testing.assert_array_equal(back.vertices, expected)
        np.testing.assert_array_equal(back.uv, uv)


def test_float32_results_are_written_with_enough_digits(tmp_path):
    mesh = quad_grid(4, 4)
    vertices = (mesh.vertices / 3).astype(np.float32)
    path = tmp_path / "f32.obj"
    fd.save_mesh(path, mesh, vertices)
    np.testing.assert_array_equal(fd.load_mesh(path).vertices.astype(np.float32), vertices)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".vtk"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_save_mesh_never_writes_a_non_finite_vertex(tmp_path, suffix, bad):
    mesh = quad_grid(4, 4)
    vertices = mesh.vertices.copy()
    vertices[5, 1] = bad
    path = tmp_path / f"out{suffix}"
    with pytest.raises(fd.FaceDriveError, match="NaN or infinite") as info:
        fd.save_mesh(path, mesh, vertices)
    assert str(path) in str(info.value)
    assert list(tmp_path.iterdir()) == []


def test_save_mesh_onto_a_folder_is_refused(tmp_path):
    folder = tmp_path / "out.obj"
    folder.mkdir()
    with pytest.raises(fd.FaceDriveError, match="is a folder") as info:
        fd.save_mesh(folder, quad_grid(3, 3))
    assert str(folder) in str(info.value)
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize("vertices, faces, message", [
    (np.eye(3), [[0, 1, 2], [0, 1]], "faces"),
    (np.eye(3), [[0, 1, 2, 1], [0, 1, 2]], "faces"),
    (np.eye(3), np.array([[True, False, True]]), "integers"),
    (np.eye(3), np.array([["0", "1", "2"]]), "integers"),
    ([["0", "0", "0"], ["1", "0", "0"], ["0", "1", "0"]], [[0, 1, 2]], "real numbers"),
    (np.eye(3) * (1 + 1j), [[0, 1, 2]], "real numbers"),
    ([[0, 0, 0], [1, 0], [0, 1, 0]], [[0, 1, 2]], "numeric"),
])
def test_mesh_refuses_wrong_types(vertices, faces, message):
    with pytest.raises(fd.FaceDriveError, match=message):
        fd.Mesh(vertices, faces)


# ----------------------------------------------------------------------------- fuzzing

_number = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64).map(repr),
    st.integers(-5, 5).map(str),
    st.sampled_from(["x", "", "1e999", "-0", "+1", "1.5e-300", "nan"]),
)
_index = st.one_of(st.integers(-8, 9).map(str), st.sampled_from(["", "a", "1.5", "--1", "99999999999999999999"]))
_corner = st.tuples(_index, st.sampled_from(["", "/", "//"]), _index, st.sampled_from(["", "/"]), _index).map(
    lambda t: "".join(t[:2]) + (t[2] if t[1] == "/" else "") + (t[3] + t[4] if t[1] in ("/", "//") else ""))
_blank = st.sampled_from([" ", "\t", "  ", " \t "])
_line = st.one_of(
    st.tuples(st.just("v"), st.lists(_number, min_size=0, max_size=4)),
    st.tuples(st.just("vt"), st.lists(_number, min_size=0, max_size=3)),
    st.tuples(st.just("vn"), st.lists(_number, min_size=3, max_size=3)),
    st.tuples(st.just("f"), st.lists(_corner, min_size=0, max_size=6)),
    st.tuples(st.sampled_from(["#", "o", "g", "s", "usemtl", "", "\\"]), st.lists(_number, max_size=2)),
)


@st.composite
def obj_text(draw):
    lines = draw(st.lists(_line, min_size=0, max_size=25))
    indent, blank = draw(st.sampled_from(["", " ", "\t"])), draw(_blank)
    newline = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    return newline.join(indent + blank.join([keyword, *fields]) for keyword, fields in lines) + newline


@FUZZ
@given(text=obj_text())
def test_fuzzed_obj_text_loads_validly_or_is_refused_in_one_line(tmp_path, text):
    path = tmp_path / "fuzz.obj"
    path.write_text(text, newline="")
    try:
        mesh = fd.load_mesh(path)
    except fd.FaceDriveError as exc:
        assert str(exc).startswith(str(path)) and "\n" not in str(exc)
        return
    assert np.isfinite(mesh.vertices).all()
    assert mesh.faces.min() >= -1 and mesh.faces.max() < mesh.n_vertices
    assert (mesh.faces[:, :3] >= 0).all()
    if mesh.face_uv is not None:
        assert mesh.face_uv.max() < len(mesh.uv) and np.isfinite(mesh.uv).all()


@st.composite
def valid_obj(draw):
    """OBJ text with vertices and faces interleaved, each corner in a random legal form; and the expected mesh."""
    blank = draw(_blank)
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    lines, vertices, faces, n_uv = [], [], [], 0
    for _ in range(draw(st.integers(1, 6))):
        for _ in range(draw(st.integers(3, 5))):
            xyz = draw(st.lists(st.floats(-1e9, 1e9, allow_nan=False, width=64), min_size=3, max_size=3))
            vertices.append(xyz)
            lines.append(draw(st.sampled_from(["", " ", "\t"])) + blank.join(["v", *map(repr, xyz)]))
            lines.append(blank.join(["vt", "0.5", "0.25"]))
            n_uv += 1
        for _ in range(draw(st.integers(0, 3))):
            corners = draw(st.lists(st.integers(0, len(vertices) - 1), min_size=3, max_size=5, unique=True))
            faces.append(corners)
            tokens = []
            for c in corners:
                relative = draw(st.booleans())
                v = str(c - len(vertices)) if relative else str(c + 1)
                t = str(c - n_uv) if relative else str(c + 1)  # one vt per v, in step
                form = draw(st.sampled_from(["v", "v/vt", "v//vn", "v/vt/vn"]))
                tokens.append({"v": v, "v/vt": f"{v}/{t}", "v//vn": f"{v}//1", "v/vt/vn": f"{v}/{t}/1"}[form])
            lines.append(blank.join(["f", *tokens]))
        lines.append("vn 0 0 1")
    if not faces:
        faces.append([0, 1, 2])
        lines.append("f 1 2 3")
    width = max(map(len, faces))
    padded = np.array([f + [-1] * (width - len(f)) for f in faces])
    return newline.join(lines) + newline, np.array(vertices), padded


@FUZZ
@given(case=valid_obj())
def test_fuzzed_legal_obj_files_load_exactly(tmp_path, case):
    text, vertices, faces = case
    path = tmp_path / "legal.obj"
    path.write_text(text, newline="")
    mesh = fd.load_mesh(path)
    np.testing.assert_array_equal(mesh.vertices, vertices)
    np.testing.assert_array_equal(mesh.faces, faces)


@st.composite
def meshes(draw):
    n = draw(st.integers(3, 30))
    exponent = draw(st.integers(-300, 300))
    coordinates = draw(st.lists(st.floats(-1e6, 1e6, allow_nan=False, width=64), min_size=3 * n, max_size=3 * n))
    vertices = np.array(coordinates).reshape(n, 3) * 10.0 ** exponent
    if not np.isfinite(vertices).all():
        vertices = np.array(coordinates).reshape(n, 3)
    k = draw(st.integers(3, 5))
    rows = draw(st.lists(st.lists(st.integers(0, n - 1), min_size=3, max_size=k), min_size=1, max_size=12))
    faces = np.full((len(rows), max(len(r) for r in rows)), -1)
    for i, row in enumerate(rows):
        faces[i, :len(row)] = row
    return fd.Mesh(vertices, faces)


@FUZZ
@given(mesh=meshes(), suffix=st.sampled_from([".obj", ".ply"]))
def test_fuzzed_meshes_round_trip_bit_for_bit(tmp_path, mesh, suffix):
    path = tmp_path / f"fuzz{suffix}"
    fd.save_mesh(path, mesh)
    back = fd.load_mesh(path)
    np.testing.assert_array_equal(back.vertices, mesh.vertices)
    np.testing.assert_array_equal(back.faces, mesh.faces)
