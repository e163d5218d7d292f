"""The command line: drive and demo work; every bad input gives one line, exit 2, nothing written."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import facedrive as fd
from facedrive.cli import main

from tests.helpers import quad_grid


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def case(tmp_path):
    """A small source mesh, a markers file, a target mesh and a positions file."""
    mesh = quad_grid(7, 6)
    src = tmp_path / "source.obj"
    fd.save_mesh(src, mesh)
    markers = [0, 6, 20, 35, 41, 17, 24]
    mk = tmp_path / "markers.json"
    mk.write_text(json.dumps(markers))
    target = mesh.vertices * [1.1, 1.0, 1.3] + [0.0, 0.2, 0.0]
    tgt = tmp_path / "target.obj"
    fd.save_mesh(tgt, mesh, target)
    pos = tmp_path / "positions.csv"
    np.savetxt(pos, target[markers], delimiter=",", header="x,y,z", comments="")
    return {"dir": tmp_path, "mesh": mesh, "src": src, "markers": mk, "idx": markers, "tgt": tgt, "target": target,
            "pos": pos}


def _files(d):
    return sorted(p.name for p in d.iterdir())


def test_drive_with_positions_writes_obj_and_ply(case, capsys):
    for suffix in (".obj", ".ply"):
        out = case["dir"] / f"driven{suffix}"
        code, stdout, _ = run(capsys, "drive", case["src"], "--markers", case["markers"], "--positions", case["pos"],
                              "-o", out, "--method", "ltsa", "--dim", "3", "--beta", "inf")
        assert code == 0, stdout
        driven = fd.load_mesh(out)
        np.testing.assert_array_equal(driven.faces, case["mesh"].faces)
        np.testing.assert_allclose(driven.vertices, case["target"], atol=1e-5)  # an affine map, LTSA d=3


def test_drive_with_target_reports_rms_and_max(case, capsys):
    out = case["dir"] / "driven.obj"
    code, stdout, _ = run(capsys, "drive", case["src"], "--markers", case["markers"], "--target", case["tgt"], "-o", out)
    assert code == 0
    assert "rms" in stdout and "max" in stdout


def test_drive_the_real_ict_obj_keeps_vertices_and_polygons(ict_dir, tmp_path, capsys):
    src = ict_dir / "generic_neutral_mesh.obj"
    markers = tmp_path / "markers.txt"
    markers.write_text("\n".join(str(i) for i in range(0, 26719, 40)))
    out = tmp_path / "jaw_driven.obj"
    code, stdout, err = run(capsys, "drive", src, "--markers", markers, "--target", ict_dir / "jawOpen.obj", "-o", out,
                            "--keep-unlabelled")
    assert code == 0, err
    source, driven = fd.load_mesh(src), fd.load_mesh(out)
    assert driven.n_vertices == 26719
    np.testing.assert_array_equal(driven.faces, source.faces)
    np.testing.assert_array_equal(driven.face_uv, source.face_uv)
    target = fd.load_mesh(ict_dir / "jawOpen.obj").vertices
    assert fd.rms(driven.vertices, target) < 0.5 * fd.rms(source.vertices, target)


def _bad(case, tmp_path):
    d = case["dir"]
    (d / "nofaces.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    (d / "nan.obj").write_text("v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (d / "garbage.obj").write_bytes(b"\xff\xfe\x00\x81" * 64)
    (d / "mesh.xyz").write_text("1 2 3\n")
    (d / "range.json").write_text(json.dumps([0, 1, 999]))
    (d / "repeat.json").write_text(json.dumps([0, 1, 1, 5]))
    (d / "short.csv").write_text("0,0,0\n1,1,1\n")
    (d / "inf.csv").write_text("\n".join(["0,0,0"] * 6 + ["inf,0,0"]) + "\n")
    two = quad_grid(4, 4)
    verts = np.concatenate([case["mesh"].vertices, two.vertices + 5])
    faces = np.concatenate([case["mesh"].faces, two.faces + case["mesh"].n_vertices])
    fd.save_mesh(d / "two.obj", fd.Mesh(verts, faces))
    np.save(d / "pos.npy", case["target"][case["idx"]])
    return d


BAD = [
    ("missing source", ["drive", "{d}/nope.obj", "--markers", "{mk}", "--positions", "{pos}", "-o", "{d}/o.obj"], "no such file"),
    ("unreadable", ["drive", "{d}/garbage.obj", "--markers", "{mk}", "--positions", "{pos}", "-o", "{d}/o.obj"], "cannot read"),
    ("unknown format", ["drive", "{d}/mesh.xyz", "--markers", "{mk}", "--positions", "{pos}", "-o", "{d}/o.obj"], "unknown"),
    ("no faces", ["drive", "{d}/nofaces.obj", "--markers", "{mk}", "--positions", "{pos}", "-o", "{d}/o.obj"], "no faces"),
    ("nan coords", ["drive", "{d}/nan.obj", "--markers", "{mk}", "--positions", "{pos}", "-o", "{d}/o.obj"], "NaN"),
    ("marker range", ["drive", "{src}", "--markers", "{d}/range.json", "--positions", "{pos}", "-o", "{d}/o.obj"], "999"),
    ("marker repeated", ["drive", "{src}", "--markers", "{d}/repeat.json", "--positions", "{pos}", "-o", "{d}/o.obj"], "repeat"),
    ("count mismatch", ["drive", "{src}", "--markers", "{mk}", "--positions", "{d}/short.csv", "-o", "{d}/o.obj"], "holds 2 positions"),
    ("non-finite", ["drive", "{src}", "--markers", "{mk}", "--positions", "{d}/inf.csv", "-o", "{d}/o.obj"], "NaN or infinite"),
    ("output is input", ["drive", "{src}", "--markers", "{mk}", "--positions", "{pos}", "-o", "{src}"], "same file"),
    ("output suffix", ["drive", "{src}", "--markers", "{mk}", "--positions", "{pos}", "-o", "{d}/o.docx"], "unknown output format"),
    ("output folder", ["drive", "{src}", "--markers", "{mk}", "--positions", "{pos}", "-o", "{d}/no/o.obj"], "does not exist"),
    ("missing markers file", ["drive", "{src}", "--markers", "{d}/none.json", "--positions", "{pos}", "-o", "{d}/o.obj"], "none.json"),
    # without anchors (the automatic ones would hold the unmarked component at rest)
    ("unlabelled component", ["drive", "{d}/two.obj", "--markers", "{mk}", "--positions", "{d}/pos.npy", "-o", "{d}/o.obj",
                              "--anchors", "none"],
     r"component 1 \(16 vertices"),
]


@pytest.mark.parametrize("label,argv,match", BAD, ids=[b[0] for b in BAD])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(case, tmp_path, capsys, label, argv, match):
    import re

    d = _bad(case, tmp_path)
    before = _files(d)
    src_bytes = case["src"].read_bytes()
    argv = [a.format(d=d, mk=case["markers"], pos=case["pos"], src=case["src"]) for a in argv]
    code, stdout, err = run(capsys, *argv)
    assert code == 2, (label, stdout, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("facedrive: error:"), err
    assert re.search(match, lines[0]), lines[0]
    assert "Traceback" not in err
    assert _files(d) == before  # no output, no temporary left behind
    assert case["src"].read_bytes() == src_bytes


def test_keep_unlabelled_component_on_request(case, tmp_path, capsys):
    d = _bad(case, tmp_path)
    code, _, err = run(capsys, "drive", d / "two.obj", "--markers", case["markers"], "--positions", d / "pos.npy",
                       "-o", d / "o.obj", "--keep-unlabelled")
    assert code == 0, err
    out = fd.load_mesh(d / "o.obj")
    np.testing.assert_allclose(out.vertices[42:], fd.load_mesh(d / "two.obj").vertices[42:], atol=1e-6)


def test_argparse_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["drive"])
    assert info.value.code == 2


@pytest.mark.parametrize("command", [[], ["drive"], ["demo"], ["animate"], ["batch"], ["bench"]])
def test_help_on_every_command(command):
    res = subprocess.run([sys.executable, "-m", "facedrive.cli", *command, "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "usage: facedrive" in res.stdout


def test_demo_writes_meshes_and_summary(tmp_path, capsys):
    from facedrive.demo import compare_methods

    rows = compare_methods(tmp_path, seed=1, methods=["sslpa-ltsa", "sslpa-lle"])
    assert {r["method"] for r in rows} == {"sslpa-ltsa", "sslpa-lle"}
    for name in ("source.obj", "truth.obj", "result_sslpa-ltsa.obj", "summary.md", "summary.json", "markers.json"):
        assert (tmp_path / name).exists()
    info = json.loads((tmp_path / "summary.json").read_text())
    assert all(r["rms"] < info["rms_no_driving"] for r in info["methods"])


def test_drive_with_anchors_holds_them(case, capsys):
    anchors = case["dir"] / "anchors.txt"
    anchors.write_text("3\n4\n5\n")
    out = case["dir"] / "anchored.obj"
    code, _, err = run(capsys, "drive", case["src"], "--markers", case["markers"], "--positions", case["pos"],
                       "-o", out, "--anchors", anchors)
    assert code == 0, err
    np.testing.assert_allclose(fd.load_mesh(out).vertices[[3, 4, 5]], case["mesh"].vertices[[3, 4, 5]], atol=0.05)
    anchors.write_text("0\n")  # vertex 0 is a marker
    code, _, err = run(capsys, "drive", case["src"], "--markers", case["markers"], "--positions", case["pos"],
                       "-o", case["dir"] / "x.obj", "--anchors", anchors)
    assert code == 2 and "also a marker" in err


def test_python_dash_m_facedrive_is_the_command():
    """``python -m facedrive`` runs the same CLI as the script, with its exit codes."""
    ok = subprocess.run([sys.executable, "-m", "facedrive", "--version"], capture_output=True, text=True)
    assert ok.returncode == 0 and fd.__version__ in ok.stdout + ok.stderr
    bad = subprocess.run([sys.executable, "-m", "facedrive", "drive", "missing.obj", "--markers", "m.txt",
                          "--positions", "p.csv", "-o", "out.obj"], capture_output=True, text=True)
    assert bad.returncode == 2 and "missing.obj" in bad.stderr and "Traceback" not in bad.stderr
