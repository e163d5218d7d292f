"""facedrive sample-data: the README's inputs, each readable by the command that uses it."""

from __future__ import annotations

import json

import numpy as np

from facedrive.cli import main
from facedrive.datasets.features import load_feature_file
from facedrive.mesh import load_mesh
from facedrive.motion import read_marker_map, read_take
from facedrive.sampledata import SAMPLE_FILES


def test_sample_data_writes_every_input_the_readme_names(tmp_path, capsys):
    assert main(["sample-data", "-o", str(tmp_path / "s")]) == 0
    out = capsys.readouterr().out
    folder = tmp_path / "s"
    assert [line.split()[1] for line in out.splitlines()] == [str(folder / n) for n in SAMPLE_FILES]
    mesh = load_mesh(folder / "neutral.obj")
    assert mesh.uv is not None and mesh.n_vertices == 11248
    take = read_take(folder / "take.c3d")
    mapping = read_marker_map(folder / "marker-map.json")
    assert set(mapping) <= set(take.marker_names) and len(mapping) == 100
    markers, _ = load_feature_file(folder / "markers.txt", mesh.n_vertices)
    assert markers.tolist() == list(mapping.values())  # the same vertices, as a plain list
    anchors, _ = load_feature_file(folder / "anchors.txt", mesh.n_vertices)
    assert not set(anchors.tolist()) & set(markers.tolist())
    positions = np.loadtxt(folder / "frame.csv", delimiter=",", skiprows=1)
    expression = load_mesh(folder / "expression.obj").vertices
    np.testing.assert_allclose(positions, expression[markers], atol=1e-5)
    with np.load(folder / "rig.npz") as rig:
        assert rig["deltas"].shape == (53, 11248, 3) and len(rig["names"]) == 53
    assert "--neutral-frames 0:30" in (folder / "README.txt").read_text()
    assert isinstance(json.loads((folder / "marker-map.json").read_text()), dict)


def test_sample_data_refuses_a_file_in_the_way(tmp_path, capsys):
    (tmp_path / "taken").write_text("x")
    assert main(["sample-data", "-o", str(tmp_path / "taken")]) == 2
    assert "not a folder" in capsys.readouterr().err
