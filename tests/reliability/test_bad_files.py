"""Hostile input files through the command line: exit 2, one line naming the file, nothing written.

Each case is a mesh or motion file that is empty, cut, binary garbage, of the wrong shape
or type, or not a file at all.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from tests.reliability.conftest import BUNDLED_C3D, MARKER_VERTICES, assert_refused, run_cli, snapshot


def _garbage(n=4096, seed=0):
    return np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes()


def _npz(path, **arrays):
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)


MOTION_CASES = {
    "empty.trc": lambda p: p.write_bytes(b""),
    "garbage.trc": lambda p: p.write_bytes(_garbage()),
    "garbage.c3d": lambda p: p.write_bytes(_garbage(8192)),
    "text.c3d": lambda p: p.write_text("PathFileType\t4\n" * 100),
    "header-only.c3d": lambda p: p.write_bytes(BUNDLED_C3D.read_bytes()[:512]),
    "cut.c3d": lambda p: p.write_bytes(BUNDLED_C3D.read_bytes()[:3000]),
    "latin1.csv": lambda p: p.write_bytes("frame,a_x,a_y,a_z\n0,\xe9,1,2\n".encode("latin-1")),
    "inf.csv": lambda p: p.write_text("frame,time,a_x,a_y,a_z\n0,0,inf,1,2\n1,0.1,1,1,2\n"),
    "ragged.csv": lambda p: p.write_text("frame,a_x,a_y,a_z\n0,1,2\n"),
    "strings.npy": lambda p: np.save(p, np.array([[["a", "b", "c"]]])),
    "flat.npy": lambda p: np.save(p, np.zeros((4, 3))),
    "pickled.npy": lambda p: np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True),
    "complex.npy": lambda p: np.save(p, np.ones((2, 1, 3), dtype=complex)),
    "garbage.npy": lambda p: p.write_bytes(b"\x93NUMPY" + _garbage(200)),
    "no-positions.npz": lambda p: _npz(p, frames=np.zeros((2, 1, 3))),
    "bad-rate.npz": lambda p: _npz(p, positions=np.zeros((2, 1, 3)), frame_rate=np.array("fast"), units="mm"),
    "zero-frames.npz": lambda p: _npz(p, positions=np.zeros((0, 1, 3)), frame_rate=30.0, units="mm"),
    "folder.trc": lambda p: p.mkdir(),
    # not regular files: a size check reads st_size 0, a read would block (FIFO) or never end (device)
    "fifo.trc": lambda p: os.mkfifo(p),
    "device.trc": lambda p: p.symlink_to("/dev/zero"),
    "device.npz": lambda p: p.symlink_to("/dev/urandom"),
    # finite numbers too large to drive (the fits' squares overflow); reading and writing them stays exact
    "huge.npz": lambda p: _npz(p, positions=np.full((4, 6, 3), 1e300), marker_names=np.array(list("abcdef")),
                               frame_rate=np.array(30.0), units=np.array("mm")),
}

MESH_CASES = {
    "empty.obj": lambda p: p.write_bytes(b""),
    "garbage.obj": lambda p: p.write_bytes(_garbage()),
    "garbage.ply": lambda p: p.write_bytes(b"ply\nformat ascii 1.0\n" + _garbage(300)),
    "cut.ply": lambda p: p.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1\n"),
    "points-only.obj": lambda p: p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
    "huge-index.obj": lambda p: p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4000000000\n"),
    "nan.obj": lambda p: p.write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
    "unknown.xyz": lambda p: p.write_text("0 0 0\n"),
    "folder.obj": lambda p: p.mkdir(),
    "fifo.obj": lambda p: os.mkfifo(p),
    "device.ply": lambda p: p.symlink_to("/dev/zero"),
    # formats meshio reads but facedrive does not pre-check, and one meshio would print-and-exit on
    "gmsh.msh": lambda p: p.write_text("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n4000000000\n"),
    "polydata.vtk": lambda p: p.write_text("# vtk DataFile Version 4.2\nx\nASCII\nDATASET POLYDATA\n"
                                           "POINTS 3 float\n0 0 0 1 0 0 0 1 0\n"),
}

MAP_CASES = {
    "fifo.json": lambda p: os.mkfifo(p),
    "device.json": lambda p: p.symlink_to("/dev/zero"),
    "beyond-mesh.json": lambda p: p.write_text(json.dumps({**MARKER_VERTICES, "a": 10**20})),
    "not-in-take.json": lambda p: p.write_text(json.dumps({**MARKER_VERTICES, "x\u2028\n<y>": 3})),
    "long-string.json": lambda p: p.write_text(json.dumps({**MARKER_VERTICES, "a": "[" * 100_000})),
    "long-name.json": lambda p: p.write_text(json.dumps({**MARKER_VERTICES, "n" * 100_000: 3})),
}


@pytest.mark.filterwarnings("error")  # a cast that discards data (complex -> real) must not pass with a warning
@pytest.mark.parametrize("name", list(MOTION_CASES))
def test_bad_motion_file(animate_case, capsys, name):
    path = animate_case["dir"] / name
    MOTION_CASES[name](path)
    out = animate_case["dir"] / "out.glb"
    before = snapshot(animate_case["dir"])
    code, _, err = run_cli(capsys, "animate", animate_case["mesh_path"], path, "--map", animate_case["map"],
                           "--units", "mm", "--frame-rate", "30", "-o", out)
    assert_refused(code, err, path)
    assert snapshot(animate_case["dir"]) == before
    if name == "complex.npy":
        assert "real numbers" in err


@pytest.mark.parametrize("name", list(MESH_CASES))
def test_bad_mesh_file(animate_case, capsys, name):
    path = animate_case["dir"] / name
    MESH_CASES[name](path)
    out = animate_case["dir"] / "out.glb"
    before = snapshot(animate_case["dir"])
    code, _, err = run_cli(capsys, "animate", path, *animate_case["common"][1:], "-o", out)
    assert_refused(code, err, path)
    assert snapshot(animate_case["dir"]) == before


@pytest.mark.parametrize("name", list(MAP_CASES))
def test_bad_marker_map(animate_case, capsys, name):
    """A map that is not a regular file, or whose entries cannot drive the mesh: one short line naming the map."""
    path = animate_case["dir"] / name
    MAP_CASES[name](path)
    before = snapshot(animate_case["dir"])
    code, _, err = run_cli(capsys, "animate", animate_case["mesh_path"], animate_case["take"], "--map", path,
                           *animate_case["common"][4:], "-o", animate_case["dir"] / "out.npz")
    assert_refused(code, err, path)
    assert len(err) < 400, err  # a user's string is cut and escaped, never echoed whole
    assert snapshot(animate_case["dir"]) == before


@pytest.mark.parametrize("vertices", ["v 1 1 1\n" * 56, "v 1e300 1e300 1e300\n" + "v 1 1 1\n" * 55])
def test_a_mesh_the_driver_cannot_normalise_is_refused_naming_the_file(animate_case, capsys, vertices):
    """Found at the driver's set-up (every vertex at one point, or beyond float32): the file is named, not 'mesh'."""
    path = animate_case["dir"] / "degenerate.obj"
    path.write_text(vertices + "".join(f"f {i} {i + 1} {i + 8}\n" for i in range(1, 40)))
    code, _, err = run_cli(capsys, "animate", path, *animate_case["common"][1:], "-o", animate_case["dir"] / "o.npz",
                           "--quiet")
    assert_refused(code, err, path)
    assert not (animate_case["dir"] / "o.npz").exists()
