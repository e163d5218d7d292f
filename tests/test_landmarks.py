"""Landmarks found on heads from their geometry (facedrive.landmarks), and among a take's markers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import facedrive as fd
from facedrive.cli import main
from facedrive.datasets.remesh import close_holes
from facedrive.errors import FaceDriveError
from facedrive.landmarks import LANDMARK_NAMES, find_landmark_markers, find_landmarks

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
DATA = Path(__file__).resolve().parents[1] / "benchmarks" / "data"
MARKER_LANDMARK = {"NoseHead": "nose_tip", "Chin": "chin", "Mouth_Lend": "mouth_left", "Mouth_Rend": "mouth_right",
                   "Leye_Outside": "eye_outer_left", "Reye_Outside": "eye_outer_right"}


def _truth(head):
    marker_vertex = json.loads((DATA / f"landmarks_{head}.json").read_text())
    return {MARKER_LANDMARK[m]: v for m, v in marker_vertex.items()}


def _errors(mesh, found, truth, cm_per_unit=1.0):
    return np.array([cm_per_unit * np.linalg.norm(mesh.vertices[found.vertices[n]] - mesh.vertices[truth[n]])
                     for n in LANDMARK_NAMES])


def _z_up(vertices):
    return vertices @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).T


def test_landmarks_of_the_ict_head_are_within_the_target(face_model):
    mesh = face_model.mesh()
    found = find_landmarks(mesh)
    error = _errors(mesh, found, _truth("ict"))
    assert error.mean() <= 0.5 and error.max() <= 1.0, error  # cm: the target
    assert list(found.as_dict()) == list(LANDMARK_NAMES)
    np.testing.assert_allclose(found.frame[1], [0, 1, 0], atol=0.3)  # Y up (the face plane leans back a little)
    np.testing.assert_allclose(found.frame[0], [1, 0, 0], atol=0.1)  # the subject's left is +X here
    assert all(0.0 <= c <= 1.0 for c in found.confidence.values())


def test_units_and_up_axis_do_not_matter(face_model):
    """The head in mm and Z up, another identity, closed eyes and mouth, in metres: the same landmarks."""
    base = face_model.mesh()
    weights = np.random.default_rng(3).standard_normal(face_model.identities.shape[0])
    closed = close_holes(face_model.mesh(face_model.face(identity_weights=weights)))
    truth = _truth("ict")
    for mesh, cm in ((fd.Mesh(10.0 * _z_up(base.vertices), base.faces), 0.1),
                     (fd.Mesh(0.01 * _z_up(closed.vertices), closed.faces), 100.0)):
        found = find_landmarks(mesh)
        error = _errors(mesh, found, truth, cm)
        assert error.mean() <= 0.5 and error.max() <= 1.0, error
        np.testing.assert_allclose(found.frame[1], [0, 0, 1], atol=0.3)  # Z up found


def test_a_remeshed_head(face_model):
    import igl

    base = face_model.mesh()
    vertices, triangles, *_ = igl.decimate(base.vertices, base.triangles(), 4000)
    mesh = fd.Mesh(vertices, triangles)
    from scipy.spatial import cKDTree

    nearest = cKDTree(vertices)
    truth = {n: int(nearest.query(base.vertices[v])[1]) for n, v in _truth("ict").items()}
    error = _errors(mesh, find_landmarks(mesh), truth)
    assert error.mean() <= 0.5 and error.max() <= 1.0, error


@pytest.mark.skipif(not (SHARED / "makehuman").exists(), reason="../shared/data/makehuman is absent")
def test_landmarks_of_the_makehuman_head():
    mesh = fd.load_mesh(SHARED / "makehuman" / "head_neutral.obj")
    error = _errors(mesh, find_landmarks(mesh), _truth("makehuman"))
    assert error.mean() <= 0.5 and error.max() <= 1.0, error


def test_not_a_face_is_refused_by_name():
    import igl

    sphere_v, sphere_f = igl.upsample(*_octahedron(), number_of_subdivs=4)
    with pytest.raises(FaceDriveError, match="no eyes and mouth found"):
        find_landmarks(fd.Mesh(sphere_v / np.linalg.norm(sphere_v, axis=1, keepdims=True), sphere_f))


def _octahedron():
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return v, f


def test_landmark_markers_of_a_layout_on_the_face(face_model):
    """Markers spread over the ICT face (and on its four landmarks), turned and in mm, the jaw opening."""
    from scipy.spatial.transform import Rotation

    from facedrive.datasets.sampling import farthest_point_sample

    mesh = face_model.mesh()
    truth = _truth("ict")
    four = np.array([truth[n] for n in ("nose_tip", "chin", "mouth_left", "mouth_right")])
    v = mesh.vertices
    face = np.flatnonzero((v[:, 2] > 7.0) & (np.abs(v[:, 0]) < 6.0) & (v[:, 1] >= v[truth["chin"], 1])
                          & (v[:, 1] < 8.0))
    picked = np.concatenate([four, farthest_point_sample(v, face, four, 40)])
    jaw = face_model.expressions[face_model.expression_names.index("jawOpen")]
    opening = np.sin(np.linspace(0, np.pi, 30))[:, None, None]
    frames = v[picked][None] + opening * jaw[picked][None]
    turn = Rotation.from_euler("xyz", [80, 10, -20], degrees=True).as_matrix()
    names = [f"m{k}" for k in picked]
    result = find_landmark_markers(10 * v[picked] @ turn.T, names, 10 * frames @ turn.T)
    for name in ("nose_tip", "chin", "mouth_left", "mouth_right"):  # cm from the true landmark (no marker sits
        marker = result.markers[name]                                 # on an eye corner in this layout)
        assert np.linalg.norm(v[int(marker[1:])] - v[truth[name]]) < 1.0, (name, marker)
    assert result.markers["nose_tip"] == f"m{truth['nose_tip']}"
    np.testing.assert_allclose(result.frame[0] @ turn, [1, 0, 0], atol=0.2)  # the subject's left: +X before the turn


@pytest.mark.skipif(not (SHARED / "animface" / "jaw.c3d").exists(), reason="../shared/data/animface is absent")
def test_landmark_markers_of_the_real_take():
    from facedrive.motion import read_take, stabilise
    from facedrive.motion.auto import choose_neutral_frames, choose_stable_markers

    take = read_take(SHARED / "animface" / "jaw.c3d")
    positions = stabilise(take, stable_markers=choose_stable_markers(take).names).positions
    neutral = positions[choose_neutral_frames(positions, take.frame_rate).frames].mean(axis=0)
    expected = {"nose_tip": "NoseHead", "chin": "Chin", "mouth_left": "Mouth_Lend", "mouth_right": "Mouth_Rend"}
    with_motion = find_landmark_markers(neutral, take.marker_names, positions)
    # the outer eye corners need the motion: the mirror pair near where the head has them that moves least
    assert with_motion.markers == {**expected, "eye_outer_left": "Leye_Outside", "eye_outer_right": "Reye_Outside"}
    assert with_motion.confidence["eye_outer_left"] > 0.5
    assert find_landmark_markers(neutral, take.marker_names, up_hint=[0, 1, 0]).markers == expected  # no motion
    assert find_landmark_markers(neutral, take.marker_names, up_hint=[0, 1, 0]).warnings == []


def test_landmarks_command(tmp_path, capsys, face_model):
    mesh_path = tmp_path / "head.obj"
    fd.save_mesh(mesh_path, face_model.mesh())
    out = tmp_path / "lm.json"
    assert main(["landmarks", str(mesh_path), "-o", str(out), "--preview", str(tmp_path / "lm.png")]) == 0
    written = json.loads(out.read_text())
    assert list(written) == list(LANDMARK_NAMES) and (tmp_path / "lm.png").stat().st_size > 0
    captured = capsys.readouterr()
    assert "confidence" in captured.err and "wrote" in captured.out
    assert main(["landmarks", str(mesh_path), "-o", str(tmp_path / "lm.txt")]) == 2  # wrong suffix
    assert not (tmp_path / "lm.txt").exists()
    assert main(["register", str(mesh_path), str(mesh_path), "-o", str(tmp_path / "m.json"),
                 "--landmark-markers", "nose=NoseHead"]) == 2
    assert "--landmark-markers" in capsys.readouterr().err


def test_a_coarse_head_says_its_landmarks_are_unsure(face_model):
    """At about 1,500 vertices an edge is about the target (1 cm): every landmark's confidence says so."""
    import igl

    base = face_model.mesh()
    vertices, triangles, *_ = igl.decimate(base.vertices, base.triangles(), 3000)
    found = find_landmarks(fd.Mesh(vertices, triangles))
    assert max(found.confidence.values()) < 0.5 and len(found.warnings) == len(LANDMARK_NAMES)
    fine = find_landmarks(base)
    assert min(fine.confidence.values()) > 0.5 and fine.warnings == []


def test_landmark_markers_of_a_dense_synthetic_take():
    """100 markers, some under the chin and on the lips: the chin is the front of the chin, the corners the outer ones."""
    from facedrive.motion import stabilise, synthesize_take

    synthetic = synthesize_take(seed=0, duration_s=3.0, actor_identity_seed=10)
    take = synthetic.take
    positions = stabilise(take, stable_markers=list(synthetic.marker_set.stable)).positions
    neutral = np.nanmean(positions[synthetic.neutral_frames], axis=0)
    seen = np.isfinite(neutral).all(axis=1)
    names = [n for n, k in zip(take.marker_names, seen, strict=True) if k]
    found = find_landmark_markers(neutral[seen], names, positions[:, seen])
    # Multi-PIE 30, 8, 54 and 48: the nose tip, the chin, the subject's left and right mouth corners
    assert found.markers == {"nose_tip": "lm_nose_03", "chin": "lm_jaw_08", "mouth_left": "lm_mouth_06",
                             "mouth_right": "lm_mouth_00", "eye_outer_left": "lm_eye_l_03",
                             "eye_outer_right": "lm_eye_r_00"}  # Multi-PIE 45 and 36
