"""Marker maps and gap reports."""

from __future__ import annotations

import json

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.mesh import Mesh
from facedrive.motion import (SurfacePoint, Take, gap_report, read_index_file, read_marker_map, resolve_marker_map,
                              write_marker_map)


def _take(names=("a", "b", "c", "d"), n_frames=5):
    return Take(np.zeros((n_frames, len(names), 3)), list(names), 30.0, source="take.c3d")


def test_read_json_and_csv(tmp_path):
    (tmp_path / "m.json").write_text(json.dumps({"b": 7, "a": 3}))
    assert read_marker_map(tmp_path / "m.json") == {"b": 7, "a": 3}
    (tmp_path / "m.csv").write_text("name,index\nb,7\na,3\n")
    assert read_marker_map(tmp_path / "m.csv") == {"b": 7, "a": 3}
    (tmp_path / "n.csv").write_text("b,7\na,3\n")  # no header row
    assert list(read_marker_map(tmp_path / "n.csv").items()) == [("b", 7), ("a", 3)]
    write_marker_map(tmp_path / "w.json", {"x": 1, "y": 2})
    assert read_marker_map(tmp_path / "w.json") == {"x": 1, "y": 2}


@pytest.mark.parametrize("text,message", [
    ("[1, 2]", "must name its markers"),
    ('{"a": "nose"}', "is not an integer"),
    ('{"a": "5"}', "is not an integer"),
    ('{"a": 1.5}', "is not an integer"),
    ('{"a": 2.0}', "is not an integer"),
    ('{"a": -1}', "negative"),
    ('{"a": true}', "is not an integer"),
    ('{"a": 1, "a": 2}', "name 'a' is repeated"),
    ('{"a": {"face": 1, "weights": [0.5, 0.4, 0.2]}}', "sum to 1.1"),
    ('{"a": {"face": 1, "weights": [1.5, -0.5, 0]}}', "negative"),
    ('{"a": {"face": 1, "weights": [1, 0]}}', "3 or 4 numbers"),
    ('{"a": {"face": 1.0, "weights": [1, 0, 0]}}', "is not an integer"),
    ('{"a": {"face": 1}}', "surface point is"),
    ("{}", "empty"),
    ("{oops", "not valid JSON"),
])
def test_bad_json_maps(tmp_path, text, message):
    (tmp_path / "m.json").write_text(text)
    with pytest.raises(FaceDriveError, match=message) as err:
        read_marker_map(tmp_path / "m.json")
    assert str(tmp_path / "m.json") in str(err.value) and "\n" not in str(err.value)


def test_bad_csv_maps(tmp_path):
    (tmp_path / "m.csv").write_text("a,1\nb,2,3\n")
    with pytest.raises(FaceDriveError, match="row 2 has 3 cells"):
        read_marker_map(tmp_path / "m.csv")
    (tmp_path / "d.csv").write_text("a,1\na,2\n")
    with pytest.raises(FaceDriveError, match="name 'a' is repeated"):
        read_marker_map(tmp_path / "d.csv")
    (tmp_path / "m.txt").write_text("1 2 3")
    with pytest.raises(FaceDriveError, match="must name its markers"):
        read_marker_map(tmp_path / "m.txt")


def test_resolve_gives_columns_and_vertices_in_map_order():
    columns, binding = resolve_marker_map(_take(), {"d": 40, "a": 10, "c": 30}, 50)
    assert columns.tolist() == [3, 0, 2] and binding.vertices.tolist() == [40, 10, 30]
    assert not binding.on_surface and binding.markers.tolist() == [40, 10, 30]


def test_resolve_matches_vicon_subject_prefixes():
    take = _take(names=("Actor:a", "Actor:b", "c"))
    columns, _ = resolve_marker_map(take, {"b": 1, "c": 2, "a": 0}, 3)
    assert columns.tolist() == [1, 2, 0]


def test_resolve_errors_name_the_problem():
    with pytest.raises(FaceDriveError, match=r"2 mapped markers are not in take.c3d: 'x', 'y'"):
        resolve_marker_map(_take(), {"a": 1, "x": 2, "y": 3}, 10)
    with pytest.raises(FaceDriveError, match="marker 'b' maps to vertex 10, outside the mesh's 10 vertices"):
        resolve_marker_map(_take(), {"a": 1, "b": 10}, 10)
    with pytest.raises(FaceDriveError, match="markers 'a' and 'c' both map to vertex 4"):
        resolve_marker_map(_take(), {"a": 4, "b": 5, "c": 4}, 10)
    with pytest.raises(FaceDriveError, match="empty"):
        resolve_marker_map(_take(), {}, 10)


def test_gap_report_finds_planted_gaps_and_empty_frames():
    positions = np.zeros((20, 3, 3))
    positions[0:3, 0] = np.nan      # a gap at the start, 3 long
    positions[8:10, 0] = np.nan     # 2 long: tolerated with max_gap_frames=2
    positions[15:20, 1] = np.nan    # a gap to the end, 5 long
    positions[11:14, :] = np.nan    # every marker: frames 11, 12, 13 are empty
    take = Take(positions, ["a", "b", "c"], 30.0)
    report = gap_report(take, max_gap_frames=2)
    found = [(g.marker, g.start, g.length) for g in report.gaps]
    assert found == [("a", 0, 3), ("a", 11, 3), ("b", 11, 3), ("b", 15, 5), ("c", 11, 3)]
    assert report.empty_frames.tolist() == [11, 12, 13]
    np.testing.assert_allclose(report.missing_fraction, [8 / 20, 8 / 20, 3 / 20])
    assert not report.ok
    assert "empty frames: 11-13" in str(report)
    every = gap_report(take, max_gap_frames=0)
    assert ("a", 8, 2) in [(g.marker, g.start, g.length) for g in every.gaps]
    assert gap_report(Take(np.zeros((4, 1, 3)), ["a"], 30.0)).ok


def test_gap_report_rejects_bad_threshold():
    with pytest.raises(FaceDriveError, match="max_gap_frames"):
        gap_report(_take(), max_gap_frames=-1)
    with pytest.raises(FaceDriveError, match="max_gap_frames"):
        gap_report(_take(), max_gap_frames=1.5)


def _quad_strip():
    # two quads side by side and one triangle: corners in file order
    vertices = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0], [3, 0, 0]], float)
    faces = np.array([[0, 1, 2, 3], [1, 4, 5, 2], [4, 6, 5, -1]])
    return Mesh(vertices, faces)


def test_surface_points_round_trip_and_give_the_weighted_point(tmp_path):
    mesh = _quad_strip()
    mapping = {"a": SurfacePoint(1, (0.25, 0.25, 0.25, 0.25)), "b": 6, "c": SurfacePoint(2, (0.2, 0.3, 0.5))}
    write_marker_map(tmp_path / "m.json", mapping)
    assert read_marker_map(tmp_path / "m.json") == mapping
    columns, binding = resolve_marker_map(_take(), mapping, mesh)
    assert columns.tolist() == [0, 1, 2]
    np.testing.assert_allclose(binding.points(mesh.vertices), [[1.5, 0.5, 0], [3, 0, 0], [2.3, 0.5, 0]])
    S = binding.weight_matrix()
    assert S.shape == (3, 7) and S.getnnz(axis=1).tolist() == [4, 1, 3]
    np.testing.assert_allclose(S @ mesh.vertices, binding.points(mesh.vertices))
    assert binding.on_surface  # a mixed map: the vertex marker is a one-hot surface point
    np.testing.assert_allclose(binding.weight_matrix().toarray()[1], np.eye(7)[6])
    assert binding.vertices[1] == 6 and binding.vertices[2] == 5  # the heaviest corner
    back = binding.as_mapping()
    assert back["a"] == mapping["a"] and back["c"] == mapping["c"]
    assert back["b"] == SurfacePoint(2, (0.0, 1.0, 0.0))  # vertex 6 as a one-hot point of its polygon
    with pytest.raises(FaceDriveError, match="need a .json map"):
        write_marker_map(tmp_path / "m.csv", mapping)


def test_surface_points_checked_against_the_mesh():
    mesh = _quad_strip()
    with pytest.raises(FaceDriveError, match="names face 3, outside the mesh's 3 faces"):
        resolve_marker_map(_take(), {"a": SurfacePoint(3, (1, 0, 0))}, mesh)
    with pytest.raises(FaceDriveError, match="gives 3 weights for face 0, which has 4 corners"):
        resolve_marker_map(_take(), {"a": SurfacePoint(0, (1, 0, 0))}, mesh)
    with pytest.raises(FaceDriveError, match="pass the mesh"):
        resolve_marker_map(_take(), {"a": SurfacePoint(0, (1, 0, 0, 0))}, 7)
    with pytest.raises(FaceDriveError, match="'a' and 'b' both map to the same point of the surface"):
        resolve_marker_map(_take(), {"a": SurfacePoint(0, (0.5, 0.5, 0, 0)), "b": SurfacePoint(0, (0.5, 0.5, 0, 0))},
                           mesh)


def test_one_reader_same_formats_and_refusals(tmp_path):
    # the formats --markers, --anchors and --map share
    (tmp_path / "list.txt").write_text("3, 1 # comment\n7\n")
    assert read_index_file(tmp_path / "list.txt") == (None, [3, 1, 7])
    (tmp_path / "named.csv").write_text("marker,vertex\nchin,12\nnose,4\n")
    assert read_index_file(tmp_path / "named.csv") == (["chin", "nose"], [12, 4])
    (tmp_path / "dup.csv").write_text("chin,12\nchin,4\n")
    (tmp_path / "dup.json").write_text('{"chin": 12, "chin": 4}')
    for name in ("dup.csv", "dup.json"):
        with pytest.raises(FaceDriveError, match="name 'chin' is repeated"):
            read_index_file(tmp_path / name)
    (tmp_path / "sp.json").write_text('{"a": {"face": 1, "weights": [1, 0, 0]}}')
    with pytest.raises(FaceDriveError, match="expected a vertex index, got a surface point"):
        read_index_file(tmp_path / "sp.json")


def test_a_gap_report_lists_a_bounded_number_of_gaps_and_keeps_them_all():
    """A long take has thousands of gaps: its text (printed on stderr) names the first few and counts the rest."""
    from facedrive.motion import Take, gap_report

    positions = np.zeros((3000, 2, 3))
    positions[5::10, 1] = np.nan  # 300 one-frame gaps
    positions[7::20] = np.nan  # 150 empty frames
    report = gap_report(Take(positions, ["a", "b"], frame_rate=30.0))
    text = str(report)
    assert len(report.gaps) == 600 and len(text.splitlines()) < 30, text  # 150 + 450
    assert "and 580 more gaps" in text and "and 130 more runs" in text
