"""``facedrive plan-markers``: a marker map the other commands read, a preview, one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

import facedrive as fd
from facedrive.cli import main
from facedrive.datasets.features import load_feature_file
from facedrive.motion import read_marker_map

from tests.helpers import quad_grid


@pytest.fixture
def grid_files(tmp_path):
    mesh = quad_grid(9, 8)
    fd.save_mesh(tmp_path / "grid.obj", mesh)
    v = mesh.vertices
    shapes = np.stack([0.1 * np.sin(np.pi * k * v[:, :1]) * np.ones((1, 3)) for k in (1.0, 1.5, 2.0, 2.5)])
    np.savez(tmp_path / "training.npz", displacements=shapes)
    return tmp_path, mesh


def test_plan_markers_writes_a_map_that_markers_and_map_read(grid_files, capsys):
    folder, mesh = grid_files
    (folder / "keep.json").write_text(json.dumps({"nose": 40, "chin": 4}))
    (folder / "exclude.txt").write_text("0 1 2 3\n")
    out = folder / "layout.json"
    code = main(["plan-markers", str(folder / "grid.obj"), "--count", "10", "--training", str(folder / "training.npz"),
                 "--keep", str(folder / "keep.json"), "--exclude", str(folder / "exclude.txt"), "-o", str(out),
                 "--preview", str(folder / "layout.png")])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert str(out) in captured.out
    mapping = read_marker_map(out)
    assert list(mapping)[:2] == ["nose", "chin"] and mapping["nose"] == 40 and len(mapping) == 10
    indices, names = load_feature_file(out, mesh.n_vertices)
    assert names == list(mapping) and not np.isin(indices, [0, 1, 2, 3]).any()
    expected = fd.plan_markers(mesh, 10, training=np.load(folder / "training.npz")["displacements"], keep=[40, 4],
                               exclude=[0, 1, 2, 3])
    assert indices.tolist() == expected.tolist()
    assert (folder / "layout.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_markers_geometry_only(grid_files, capsys):
    folder, _ = grid_files
    assert main(["plan-markers", str(folder / "grid.obj"), "--count", "6", "--driver", "biharmonic",
                 "-o", str(folder / "geo.json")]) == 0
    assert len(read_marker_map(folder / "geo.json")) == 6


@pytest.mark.parametrize("extra, message", [
    (["--count", "0"], "--count must be an integer >= 1"),
    (["--count", "5", "--training", "missing.npz"], "no such file"),
    (["--count", "500"], "fewer than the 500 wanted"),
    (["--count", "5", "-o", "layout.txt"], "unknown output format"),
])
def test_bad_input_exits_2_with_one_line(grid_files, capsys, extra, message, monkeypatch):
    folder, _ = grid_files
    monkeypatch.chdir(folder)
    argv = ["plan-markers", "grid.obj"] + extra
    if "-o" not in extra:
        argv += ["-o", "layout.json"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (folder / "layout.json").exists()


def test_output_may_not_overwrite_an_input(grid_files, capsys):
    folder, _ = grid_files
    assert main(["plan-markers", str(folder / "grid.obj"), "--count", "4", "-o", str(folder / "training.npz")]) == 2
    assert np.load(folder / "training.npz")["displacements"].shape[0] == 4


def test_drive_with_a_prior_file(tmp_path, capsys, face_model):
    """``drive --prior`` is FaceDriver(prior=): same result, and closer to a target in the prior's span."""
    mesh = face_model.mesh()
    fd.save_mesh(tmp_path / "head.obj", mesh)
    training = face_model.expressions[:12].astype(np.float64)
    np.savez(tmp_path / "prior.npz", displacements=training)
    markers = np.arange(0, face_model.n_vertices, 150)
    (tmp_path / "markers.txt").write_text(" ".join(map(str, markers)))
    target = mesh.vertices + np.tensordot(np.linspace(0.3, 0.8, 12), training, axes=1)
    fd.save_mesh(tmp_path / "target.obj", mesh, target)
    for name, extra in (("plain.obj", []), ("prior.obj", ["--prior", str(tmp_path / "prior.npz")])):
        code = main(["drive", str(tmp_path / "head.obj"), "--markers", str(tmp_path / "markers.txt"),
                     "--target", str(tmp_path / "target.obj"), "-o", str(tmp_path / name), "--anchors", "none"] + extra)
        assert code == 0, capsys.readouterr().err
    loaded = fd.load_mesh(tmp_path / "target.obj").vertices
    plain = fd.rms(fd.load_mesh(tmp_path / "plain.obj").vertices, loaded)
    with_prior = fd.load_mesh(tmp_path / "prior.obj").vertices
    expected = fd.FaceDriver(fd.load_mesh(tmp_path / "head.obj"), markers, prior=training).drive(loaded[markers])
    assert np.allclose(with_prior, expected, atol=1e-5)
    assert fd.rms(with_prior, loaded) < plain
    assert main(["drive", str(tmp_path / "head.obj"), "--markers", str(tmp_path / "markers.txt"), "--target",
                 str(tmp_path / "target.obj"), "-o", str(tmp_path / "x.obj"), "--prior", str(tmp_path / "no.npz")]) == 2
    assert "no such file" in capsys.readouterr().err
