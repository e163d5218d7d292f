"""Inputs whose stated sizes are lies: refused by file name, exit 2, before anything is allocated.

Every reader believes some count in its file: an ``.npy`` header's shape, a ZIP member's
uncompressed size, the frame numbers of a CSV, the marker names of a TRC, the corner count
of a polygon, the element counts of a PLY or OFF header. Each case below states a size far
beyond the file's real size or the read budget (``facedrive.limits``); the reader must
refuse it naming the file, with exit code 2 from the command line, and in well under the
time or memory that believing it would take.
"""

from __future__ import annotations

import io
import resource
import zipfile

import numpy as np
import pytest

import facedrive as fd
from facedrive import limits
from facedrive.motion import read_take

from tests.reliability.conftest import assert_refused, run_cli


def _npy_bytes(shape, dtype="<f8", payload: bytes = b"") -> bytes:
    """An .npy file whose header states ``shape`` but which holds only ``payload``."""
    header = {"descr": np.dtype(dtype).str, "fortran_order": False, "shape": tuple(shape)}
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, header)
    return buffer.getvalue() + payload


def _lying_takes(folder):
    """One file per take format, each stating a size it does not hold; -> {path: what it lies about}."""
    cases = {}
    npy = folder / "billion_frames.npy"
    npy.write_bytes(_npy_bytes((10**9, 41, 3), payload=bytes(4096)))
    cases[npy] = "header"
    member = folder / "member.npz"  # a header inside the archive that claims more than the member holds
    with zipfile.ZipFile(member, "w") as archive:
        archive.writestr("positions.npy", _npy_bytes((10**9, 41, 3), payload=bytes(4096)))
    cases[member] = "header"
    csv_long = folder / "far_frames.csv"
    csv_long.write_text("frame,marker,x,y,z\n0,a,1,2,3\n2000000000,a,1,2,3\n")
    cases[csv_long] = "frame numbers"
    csv_wide = folder / "far_frames_wide.csv"
    csv_wide.write_text("frame,a_x,a_y,a_z\n0,1,2,3\n2000000000,1,2,3\n")
    cases[csv_wide] = "frame numbers"
    names = "\t".join(f"m{j}\t\t" for j in range(300_000))
    trc = folder / "many_names.trc"
    trc.write_text("PathFileType\t4\t(X/Y/Z)\tx.trc\nDataRate\tUnits\n30\tmm\nFrame#\tTime\t" + names + "\n\n"
                   + "".join(f"{f + 1}\t{f / 30}\t1\t2\t3\n" for f in range(1000)))
    cases[trc] = "rows"
    return cases


def test_every_take_reader_refuses_a_stated_size_it_cannot_hold(tmp_path, capsys, animate_case):
    for path in _lying_takes(tmp_path):
        with pytest.raises(fd.FaceDriveError) as info:
            read_take(path, units="mm", frame_rate=30.0)
        message = str(info.value)
        assert message.startswith(str(path)) and "\n" not in message, message
        code, _, err = run_cli(capsys, "animate", animate_case["mesh_path"], path, "--map", animate_case["map"],
                               "--units", "mm", "--frame-rate", "30", "-o", tmp_path / "out.npz")
        assert_refused(code, err, path)
    assert not (tmp_path / "out.npz").exists()


def test_a_zip_bomb_is_refused_before_it_is_inflated(tmp_path, monkeypatch):
    # 24 MiB of zeros compress to about 24 KiB; the budget is set below it, as a 4.8 GB member is above the default
    bomb = tmp_path / "bomb.npz"
    np.savez_compressed(bomb, positions=np.zeros((2**20, 1, 3)))
    assert bomb.stat().st_size < 2**20
    monkeypatch.setenv(limits.READ_BUDGET_ENV, "8")
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(fd.FaceDriveError, match=r"read budget \(set FACEDRIVE_READ_BUDGET_MB") as info:
        read_take(bomb)
    assert str(info.value).startswith(str(bomb))
    # nothing the size of the inflated member was allocated (ru_maxrss is in KiB)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 16 * 1024
    monkeypatch.setenv(limits.READ_BUDGET_ENV, "64")
    assert read_take(bomb, units="mm", frame_rate=30.0).n_frames == 2**20


def test_a_member_that_states_less_than_its_header_claims_is_refused(tmp_path):
    path = tmp_path / "short_member.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("positions.npy", _npy_bytes((1000, 2, 3), payload=np.zeros(60).tobytes()))
    with pytest.raises(fd.FaceDriveError, match=r"array 'positions': the array header claims shape \(1000, 2, 3\)"):
        read_take(path, units="mm", frame_rate=30.0)


def test_the_read_budget_is_a_stated_number(monkeypatch):
    monkeypatch.delenv(limits.READ_BUDGET_ENV, raising=False)
    assert limits.read_budget_bytes() == 2048 * 2**20
    monkeypatch.setenv(limits.READ_BUDGET_ENV, "many")
    with pytest.raises(fd.FaceDriveError, match="FACEDRIVE_READ_BUDGET_MB"):
        limits.read_budget_bytes()


def _lying_meshes(folder):
    cases = []
    polygon = folder / "huge_polygon.obj"  # 20,000 triangles and one polygon of 200,000 corners
    vertices = "".join(f"v {i % 7} {i % 11} {i % 13}\n" for i in range(1000))
    triangles = "f 1 2 3\n" * 20_000
    polygon.write_text(vertices + triangles + "f " + " ".join(str(i % 1000 + 1) for i in range(200_000)) + "\n")
    cases.append(polygon)
    ply = folder / "billion_vertices.ply"
    ply.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000\nproperty float x\n"
                    b"property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                    b"end_header\n" + bytes(64))
    cases.append(ply)
    ascii_ply = folder / "billion_vertices_ascii.ply"
    ascii_ply.write_text("ply\nformat ascii 1.0\nelement vertex 1000000000\nproperty float x\nproperty float y\n"
                         "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                         "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    cases.append(ascii_ply)
    off = folder / "billion_faces.off"
    off.write_text("OFF\n3 1000000000 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    cases.append(off)
    return cases


def test_every_mesh_reader_refuses_a_stated_size_it_cannot_hold(tmp_path, capsys, animate_case):
    for path in _lying_meshes(tmp_path):
        with pytest.raises(fd.FaceDriveError) as info:
            fd.load_mesh(path)
        assert str(info.value).startswith(str(path)), str(info.value)
        code, _, err = run_cli(capsys, "animate", path, animate_case["take"], "--map", animate_case["map"],
                               "-o", tmp_path / "out.npz")
        assert_refused(code, err, path)


def test_positions_for_drive_refuse_a_lying_header_and_complex_numbers(tmp_path, capsys, animate_case):
    markers = tmp_path / "markers.txt"
    markers.write_text("0\n7\n27\n")
    lying = tmp_path / "lying.npy"
    lying.write_bytes(_npy_bytes((10**9, 3), payload=bytes(72)))
    complex_positions = tmp_path / "complex.npy"
    np.save(complex_positions, np.ones((3, 3)) * (1 + 1j))
    for positions in (lying, complex_positions):
        code, _, err = run_cli(capsys, "drive", animate_case["mesh_path"], "--markers", markers,
                               "--positions", positions, "-o", tmp_path / "out.obj")
        assert_refused(code, err, positions)
    assert not (tmp_path / "out.obj").exists()


def test_a_glb_accessor_that_claims_more_rows_than_its_bytes_is_refused(tmp_path):
    import json
    import struct

    from facedrive.export import read_glb, write_glb

    mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    good = tmp_path / "good.glb"
    write_glb(good, mesh, mesh.vertices + np.zeros((3, 1, 3)) + [[[0, 0, 0.1]]], 25.0)
    data = good.read_bytes()
    json_length = struct.unpack_from("<I", data, 12)[0]
    document = json.loads(data[20:20 + json_length])
    rest = data[20 + json_length:]
    position = document["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    for name, lie in (("count", {"count": 10**9}), ("stride", {"stride": 0, "count": 10**9})):
        hostile = json.loads(json.dumps(document))
        accessor = hostile["accessors"][position]
        accessor["count"] = lie["count"]
        if "stride" in lie:
            hostile["bufferViews"][accessor["bufferView"]]["byteStride"] = lie["stride"]
        chunk = json.dumps(hostile).encode()
        chunk += b" " * (-len(chunk) % 4)
        body = struct.pack("<II", len(chunk), 0x4E4F534A) + chunk + rest
        path = tmp_path / f"{name}.glb"
        path.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)
        with pytest.raises(fd.FaceDriveError) as info:
            read_glb(path)
        assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


def _vtu_with_points_array(folder, name, header_words, payload: bytes):
    """A valid VTU of one triangle (written by save_mesh, zlib-compressed) whose points array is replaced."""
    import base64
    import re

    path = folder / name
    fd.save_mesh(path, fd.Mesh(np.eye(3), [[0, 1, 2]]))
    text = path.read_text()
    header = base64.b64encode(np.array(header_words, dtype="<u4").tobytes()).decode()
    blob = base64.b64encode(payload).decode()
    points = re.search(r'(<Points>\s*<DataArray[^>]*>)([^<]*)(</DataArray>)', text)
    assert points, text[:400]
    path.write_text(text[:points.start(2)] + header + blob + text[points.end(2):])
    return path


def _lying_meshio_meshes(folder):
    """Legacy VTK, VTU and STL files whose counts, attributes or compressed blocks state sizes they do not hold."""
    import zlib

    cases = []
    grid = ("CELLS 1 4\n3 0 1 2\nCELL_TYPES 1\n5\n")
    for kind, body in (("ascii", "0 0 0 1 0 0 0 1 0\n"), ("binary", None)):
        path = folder / f"billion_points_{kind}.vtk"
        head = f"# vtk DataFile Version 4.2\nx\n{kind.upper()}\nDATASET UNSTRUCTURED_GRID\nPOINTS 4000000000 float\n"
        path.write_bytes(head.encode() + (body.encode() if body else np.eye(3, dtype=">f4").tobytes() + b"\n")
                         + grid.encode())
        cases.append(path)
    field = folder / "billion_field_tuples.vtk"  # a FIELD array's own "name components tuples type" line
    field.write_text("# vtk DataFile Version 4.2\nx\nASCII\nDATASET UNSTRUCTURED_GRID\nPOINTS 3 float\n"
                     "0 0 0 1 0 0 0 1 0\n" + grid + "POINT_DATA 3\nFIELD attributes 1\nweights 1 3000000000 float\n"
                     "0 0 0\n")
    cases.append(field)
    dims = folder / "generated_grid.vtk"  # structured points: DIMENSIONS makes meshio build every point itself
    dims.write_text("# vtk DataFile Version 4.2\nx\nASCII\nDATASET STRUCTURED_POINTS\nDIMENSIONS 100000 100000 1\n"
                    "ORIGIN 0 0 0\nSPACING 1 1 1\n")
    cases.append(dims)
    piece = folder / "billion_points.vtu"
    fd.save_mesh(piece, fd.Mesh(np.eye(3), [[0, 1, 2]]))
    piece.write_text(piece.read_text().replace('NumberOfPoints="3"', 'NumberOfPoints="4000000000"'))
    cases.append(piece)
    zeros = zlib.compress(bytes(64 * 2**20), 9)  # 64 MiB of zeros in about 64 KiB
    cases.append(_vtu_with_points_array(folder, "bomb_small_header.vtu", [1, 72, 72, len(zeros)], zeros))
    cases.append(_vtu_with_points_array(folder, "bomb_stated.vtu", [64, 2**25, 2**25] + [len(zeros)] * 64,
                                        zeros * 64))
    wrapped = folder / "wrapped_count.stl"  # 84 + 50 n equals the size only in 32-bit arithmetic
    count = (2**32 + 100 * 50) // 50
    wrapped.write_bytes(bytes(80) + count.to_bytes(4, "little") + bytes((84 + 50 * count) % 2**32 - 84))
    cases.append(wrapped)
    return cases


def test_every_meshio_format_refuses_a_stated_size_it_cannot_hold(tmp_path, capsys, animate_case, monkeypatch):
    """VTK counts, VTU piece sizes and compressed blocks: refused by file name, exit 2, nothing inflated whole."""
    monkeypatch.setenv(limits.READ_BUDGET_ENV, "256")  # the bombs state 2 GiB, so a small budget shows the class
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    for path in _lying_meshio_meshes(tmp_path):
        resource.setrlimit(resource.RLIMIT_AS, (4 * 2**30, hard))  # believing any of them would need far more
        try:
            with pytest.raises(fd.FaceDriveError) as info:
                fd.load_mesh(path)
        finally:
            resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        assert str(info.value).startswith(str(path)), str(info.value)
        code, _, err = run_cli(capsys, "animate", path, animate_case["take"], "--map", animate_case["map"],
                               "-o", tmp_path / "out.npz")
        assert_refused(code, err, path)
    assert not (tmp_path / "out.npz").exists()


@pytest.mark.filterwarnings("error")  # and without a raw warning (meshio's STL count test overflows on text files)
def test_meshio_formats_that_hold_what_they_state_still_read(tmp_path):
    """The checks refuse lies only: every written format, compressed VTU included, reads back whole."""
    mesh = fd.Mesh(np.random.default_rng(0).normal(size=(40, 3)), np.arange(60).reshape(20, 3) % 40)
    for suffix in (".ply", ".stl", ".vtk", ".vtu"):
        path = tmp_path / f"mesh{suffix}"
        fd.save_mesh(path, mesh)
        back = fd.load_mesh(path)
        assert back.n_faces == mesh.n_faces, suffix


def test_a_mesh_format_without_a_size_check_or_a_corrupt_one_is_a_one_line_refusal(tmp_path, capsys, animate_case):
    """No format reaches meshio unchecked, and meshio's own print-and-exit never reaches the user."""
    gmsh = tmp_path / "head.msh"
    gmsh.write_text("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n4000000000\n")
    corrupt = tmp_path / "corrupt.vtk"  # a dataset meshio does not read: it would print, then sys.exit(1)
    corrupt.write_text("# vtk DataFile Version 4.2\nx\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0 1 0 0 0 1 0\n")
    for path in (gmsh, corrupt):
        with pytest.raises(fd.FaceDriveError) as info:
            fd.load_mesh(path)
        assert str(info.value).startswith(str(path)), str(info.value)
        code, out, err = run_cli(capsys, "animate", path, animate_case["take"], "--map", animate_case["map"],
                                 "-o", tmp_path / "out.npz")
        assert_refused(code, err, path)
        assert out == ""
