"""Mesh I/O keeps vertex order and polygons exactly; bad files get clear errors."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.mesh import connected_components, edges, triangulate


def test_real_ict_obj_loads_in_file_order(ict_dir):
    mesh = fd.load_mesh(ict_dir / "generic_neutral_mesh.obj")
    model = np.load(ict_dir / "ict_face_model.npz")
    assert mesh.n_vertices == 26719
    np.testing.assert_allclose(mesh.vertices, model["neutral"], atol=1e-5)  # the npz is float32
    np.testing.assert_array_equal(mesh.faces, model["faces"])  # quads stay quads, triangles padded
    assert mesh.uv is not None and mesh.face_uv.shape == mesh.faces.shape


def test_obj_round_trip_keeps_vertices_polygons_and_uvs(ict_dir, tmp_path):
    mesh = fd.load_mesh(ict_dir / "jawOpen.obj")
    out = tmp_path / "copy.obj"
    fd.save_mesh(out, mesh)
    back = fd.load_mesh(out)
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    np.testing.assert_array_equal(back.face_uv, mesh.face_uv)
    np.testing.assert_allclose(back.uv, mesh.uv, atol=1e-6)


@pytest.mark.parametrize("suffix", [".ply", ".vtk", ".vtu"])
def test_meshio_formats_keep_mixed_polygons_in_order(tmp_path, suffix):
    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0.5]], dtype=float)
    faces = np.array([[0, 1, 2, 3], [1, 4, 2, -1], [4, 5, 2, -1]])
    mesh = fd.Mesh(verts, faces)
    fd.save_mesh(tmp_path / f"m{suffix}", mesh)
    back = fd.load_mesh(tmp_path / f"m{suffix}")
    np.testing.assert_allclose(back.vertices, verts)
    np.testing.assert_array_equal(back.faces, faces)


def test_obj_with_negative_indices_and_extra_tokens(tmp_path):
    p = tmp_path / "neg.obj"
    p.write_text("v 0 0 0 1 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf -3//1 -2//1 -1//1\n")
    mesh = fd.load_mesh(p)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2]])


def test_topology_helpers():
    faces = np.array([[0, 1, 2, 3], [1, 4, 2, -1]])
    np.testing.assert_array_equal(triangulate(faces), [[0, 1, 2], [0, 2, 3], [1, 4, 2]])
    e = edges(faces)
    assert [0, 2] not in e.tolist()  # a quad's diagonal is no edge
    assert len(e) == 6
    n, labels = connected_components(6, faces)
    assert n == 2 and labels[5] != labels[0]


@pytest.mark.parametrize(
    "content,match",
    [
        ("", "no vertices"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"),
        ("v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "NaN or infinite"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "outside"),
        ("v 0 0 0\nv 1 0 x\nv 0 1 0\nf 1 2 3\n", "three numbers"),
        ("v 0 0 0\nv 1 0 0\nf 1 2\n", "fewer than 3"),
    ],
)
def test_bad_obj_files(tmp_path, content, match):
    p = tmp_path / "bad.obj"
    p.write_text(content)
    with pytest.raises(fd.FaceDriveError, match=match) as info:
        fd.load_mesh(p)
    assert str(p) in str(info.value)


def test_missing_unknown_and_binary_files(tmp_path):
    with pytest.raises(fd.FaceDriveError, match="no such file"):
        fd.load_mesh(tmp_path / "nope.obj")
    unknown = tmp_path / "mesh.xyz123"
    unknown.write_text("hello")
    with pytest.raises(fd.FaceDriveError, match="unknown mesh format"):
        fd.load_mesh(unknown)
    binary = tmp_path / "garbage.obj"
    binary.write_bytes(b"\xff\xfe\x00\x81" * 100)
    with pytest.raises(fd.FaceDriveError, match="cannot read"):
        fd.load_mesh(binary)
    with pytest.raises(fd.FaceDriveError, match="not a file"):
        fd.load_mesh(tmp_path)


def test_save_is_atomic_and_checks_the_suffix(tmp_path, grid):
    with pytest.raises(fd.FaceDriveError, match="unknown output mesh format"):
        fd.save_mesh(tmp_path / "out.abc", grid)
    with pytest.raises(fd.FaceDriveError, match="does not exist"):
        fd.save_mesh(tmp_path / "no" / "out.obj", grid)
    target = tmp_path / "keep.obj"
    target.write_text("old content")

    class Boom(RuntimeError):
        pass

    def failing(tmp):
        tmp.write_text("half")
        raise Boom

    from facedrive.files import atomic_write

    with pytest.raises(Boom):
        atomic_write(target, failing)
    assert target.read_text() == "old content"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.obj"]  # no temporary left behind
