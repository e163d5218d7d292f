"""Registration of a take's markers on a mesh and its front skin."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from facedrive.cli import main
from facedrive.errors import FaceDriveError
from facedrive.motion import SurfacePoint, Take, read_marker_map, resolve_marker_map
from facedrive.register import front_skin, register_markers

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
LANDMARKS = Path(__file__).resolve().parents[1] / "benchmarks" / "data"


def _actor(face_model, seed=0):
    """Markers on random front-skin points of a known similarity copy of the ICT head, in mm."""
    rng = np.random.default_rng(seed)
    mesh = face_model.mesh()
    tris = mesh.triangles()
    p = mesh.vertices[tris]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    facing = normal[:, 2] > 0.5 * np.linalg.norm(normal, axis=1)  # clearly front, not at the skin's edge
    front = np.flatnonzero(front_skin(mesh, [0.0, 0.0, 1.0]) & facing)
    tris = tris[rng.choice(front, 30, replace=False)]
    w = rng.dirichlet(np.ones(3), size=30)
    points = np.einsum("mk,mkc->mc", w, mesh.vertices[tris])
    lm = face_model.landmarks[[30, 8, 36, 45, 48, 54]]
    points = np.concatenate([mesh.vertices[lm], points])
    names = ["nose", "chin", "eye_r", "eye_l", "mouth_r", "mouth_l"] + [f"m{i}" for i in range(30)]
    R = Rotation.from_euler("xyz", [3, -5, 2], degrees=True).as_matrix()
    actor = 10.0 * 1.1 * points @ R.T + [40.0, 700.0, 5.0]  # mm, bigger, moved and turned
    take = Take(np.repeat(actor[None], 4, axis=0), names, 30.0, units="mm", up_axis="y")
    return mesh, take, points, dict(zip(names[:6], lm.tolist(), strict=True))


def test_registration_recovers_markers_on_a_known_surface(face_model):
    mesh, take, points, landmarks = _actor(face_model)
    reg = register_markers(mesh, take, landmarks, stable_markers=["nose", "eye_r", "eye_l", "m0"])
    assert reg.converged
    # cm: the markers are on the surface; eye corners sit on the lid margin, at the edge of the front skin
    assert np.median(reg.distance) < 0.01 and reg.distance.max() < 0.1
    assert np.median(np.linalg.norm(reg.points - points, axis=1)) < 0.05  # half a millimetre of slide
    assert all(isinstance(v, SurfacePoint) for v in reg.mapping.values())
    _, binding = resolve_marker_map(take, reg.mapping, mesh)
    np.testing.assert_allclose(binding.points(mesh.vertices), reg.points, atol=1e-9)
    assert reg.scale == pytest.approx(1 / 1.1, rel=0.01)  # mm -> cm first, then the 1.1 enlargement


def test_registration_refusals(face_model):
    mesh, take, _, landmarks = _actor(face_model)
    with pytest.raises(FaceDriveError, match="at least 3"):
        register_markers(mesh, take, dict(list(landmarks.items())[:2]))
    with pytest.raises(FaceDriveError, match="not in the take"):
        register_markers(mesh, take, {**landmarks, "absent": 3})
    with pytest.raises(FaceDriveError, match="outside the mesh"):
        register_markers(mesh, take, {**landmarks, "nose": mesh.n_vertices})
    # landmarks right, the other markers scattered 4 cm off any surface: not this face, no map comes out
    noise = np.random.default_rng(1).normal(size=(1, take.n_markers, 3)) * 40.0
    noise[:, :6] = 0.0
    scattered = take.positions + noise
    with pytest.raises(FaceDriveError, match="no map written"):
        register_markers(mesh, Take(scattered, take.marker_names, 30.0, units="mm"), landmarks,
                         stable_markers=["nose", "eye_r", "eye_l", "m0"])
    sparse = take.positions.copy()
    sparse[:, 2:] = np.nan  # no frame holds enough markers
    empty = Take(sparse, take.marker_names, 30.0, units="mm")
    with pytest.raises(FaceDriveError):
        register_markers(mesh, empty, landmarks, stable_markers=["nose", "eye_r", "eye_l"])


def test_front_skin_excludes_the_back_and_the_inside(face_model):
    mesh = face_model.mesh()
    front = front_skin(mesh, [0.0, 0.0, 1.0])
    centres = mesh.vertices[mesh.triangles()].mean(axis=1)
    assert not front[centres[:, 2] < np.percentile(centres[:, 2], 5)].any()  # the back of the head
    assert front[np.isin(mesh.triangles(), face_model.landmarks[30]).any(axis=1)].any()  # the nose tip


@pytest.mark.skipif(not (SHARED / "animface" / "jaw.c3d").exists(), reason="../shared/data/animface is absent")
def test_register_command_on_the_real_take(tmp_path, capsys):
    out = tmp_path / "map.json"
    code = main(["register", str(SHARED / "makehuman" / "head_neutral.obj"), str(SHARED / "animface" / "jaw.c3d"),
                 "--landmarks", str(LANDMARKS / "landmarks_makehuman.json"), "-o", str(out)])
    assert code == 0
    mapping = read_marker_map(out)
    assert len(mapping) == 41 and all(isinstance(v, SurfacePoint) for v in mapping.values())
    bad = tmp_path / "lm.json"
    bad.write_text(json.dumps({"NoseHead": 297, "Chin": 1624}))
    assert main(["register", str(SHARED / "makehuman" / "head_neutral.obj"), str(SHARED / "animface" / "jaw.c3d"),
                 "--landmarks", str(bad), "-o", str(tmp_path / "b.json")]) == 2
    assert not (tmp_path / "b.json").exists()
    assert "at least 3" in capsys.readouterr().err


@pytest.mark.heavy
@pytest.mark.skipif(not (SHARED / "animface" / "jaw.c3d").exists(), reason="../shared/data/animface is absent")
def test_register_refine_writes_the_refined_map_and_its_report(tmp_path, capsys):
    out, report = tmp_path / "map.json", tmp_path / "report.json"
    head, take = str(SHARED / "makehuman" / "head_neutral.obj"), str(SHARED / "animface" / "jaw.c3d")
    landmarks = str(LANDMARKS / "landmarks_makehuman.json")
    assert main(["register", head, take, "--landmarks", landmarks, "-o", str(out), "--refine", "--report",
                 str(report)]) == 0
    written = json.loads(report.read_text())
    refinement = written["refinement"]
    assert set(refinement["markers"]) == set(read_marker_map(out)) and len(refinement["markers"]) == 41
    assert refinement["loo_rms_after"] < refinement["loo_rms_before"]
    assert all(0 <= m["moved"] <= refinement["radius"] + 1e-9 for m in refinement["markers"].values())
    assert "refined by the take's motion" in capsys.readouterr().out
    assert main(["register", head, take, "--landmarks", landmarks, "-o", str(tmp_path / "plain.json"), "--report",
                 str(tmp_path / "plain_report.json")]) == 0
    assert json.loads((tmp_path / "plain_report.json").read_text())["refinement"] is None
    assert main(["register", head, take, "-o", str(tmp_path / "x.json"), "--report", str(tmp_path / "x.txt")]) == 2


def _moving_layout(face_model):
    """A 44-marker layout on the ICT face (its four lower landmarks among them), in mm, turned, the jaw opening."""
    from facedrive.datasets.sampling import farthest_point_sample

    mesh = face_model.mesh()
    v = mesh.vertices
    hand = json.loads((LANDMARKS / "landmarks_ict.json").read_text())
    four = np.array([hand[n] for n in ("NoseHead", "Chin", "Mouth_Lend", "Mouth_Rend")])
    face = np.flatnonzero((v[:, 2] > 7.0) & (np.abs(v[:, 0]) < 6.0) & (v[:, 1] >= v[hand["Chin"], 1]) & (v[:, 1] < 8.0))
    picked = np.concatenate([four, farthest_point_sample(v, face, four, 40)])
    jaw = face_model.expressions[face_model.expression_names.index("jawOpen")]
    opening = 0.6 * np.sin(np.linspace(0, 2 * np.pi, 60)) ** 2
    frames = v[picked][None] + opening[:, None, None] * jaw[picked][None]
    turn = Rotation.from_euler("xyz", [4, -6, 3], degrees=True).as_matrix()
    take = Take(10.0 * frames @ turn.T + [40.0, 700.0, 5.0], [f"m{k}" for k in picked], 60.0, units="mm")
    return mesh, take, v[picked]


def test_registration_without_landmarks_finds_them_on_both_sides(face_model):
    mesh, take, points = _moving_layout(face_model)
    reg = register_markers(mesh, take)
    assert reg.converged
    assert np.median(np.linalg.norm(reg.points - points, axis=1)) < 0.2  # cm from where the markers really are
    assert any("landmarks found automatically" in w for w in reg.warnings)
    # the user names some of the take's markers: the same registration
    named = register_markers(mesh, take, landmark_markers={"nose_tip": take.marker_names[0]})
    np.testing.assert_allclose(named.points, reg.points, atol=1e-6)
    with pytest.raises(FaceDriveError, match="'absent' is not among the markers"):
        register_markers(mesh, take, landmark_markers={"chin": "absent"})


def test_register_command_refuses_an_unknown_landmark_marker_before_any_work(tmp_path, capsys):
    from facedrive.motion import synthesize_take, write_c3d

    take, mesh = tmp_path / "take.c3d", tmp_path / "mesh.obj"
    write_c3d(take, synthesize_take(seed=0, duration_s=0.2).take)
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    out = tmp_path / "map.json"
    assert main(["register", str(mesh), str(take), "--landmark-markers", "chin=NoSuch",
                 "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'NoSuch' is not among the markers" in err and not out.exists()


def test_a_left_right_swap_is_diagnosed_by_name(face_model):
    mesh, take, _, landmarks = _actor(face_model)
    swapped = {**landmarks, "eye_r": landmarks["eye_l"], "eye_l": landmarks["eye_r"],
               "mouth_r": landmarks["mouth_l"], "mouth_l": landmarks["mouth_r"]}
    with pytest.raises(FaceDriveError, match=r"left and right swapped \(.*eye.*\) it fits"):
        register_markers(mesh, take, swapped, stable_markers=["nose", "eye_r", "eye_l", "m0"])


@pytest.mark.skipif(not (SHARED / "animface" / "jaw.c3d").exists(), reason="../shared/data/animface is absent")
def test_register_command_without_landmarks_on_the_real_take(tmp_path, capsys):
    head, take = SHARED / "makehuman" / "head_neutral.obj", SHARED / "animface" / "jaw.c3d"
    out = tmp_path / "map.json"
    assert main(["register", str(head), str(take), "-o", str(out)]) == 0
    assert len(read_marker_map(out)) == 41
    assert "landmarks found automatically: nose_tip=NoseHead, chin=Chin" in capsys.readouterr().err
    # the landmarks of `facedrive landmarks` as the mesh's side, the take's side named
    found = tmp_path / "lm.json"
    assert main(["landmarks", str(head), "-o", str(found)]) == 0
    assert main(["register", str(head), str(take), "--landmarks", str(found), "-o", str(tmp_path / "m2.json"),
                 "--landmark-markers", "nose_tip=NoseHead,chin=Chin,mouth_left=Mouth_Lend,mouth_right=Mouth_Rend,"
                 "eye_outer_left=Leye_Outside,eye_outer_right=Reye_Outside"]) == 0
    capsys.readouterr()
    swapped = tmp_path / "swapped.json"
    hand = json.loads((LANDMARKS / "landmarks_makehuman.json").read_text())
    hand["Mouth_Lend"], hand["Mouth_Rend"] = hand["Mouth_Rend"], hand["Mouth_Lend"]
    hand["Leye_Outside"], hand["Reye_Outside"] = hand["Reye_Outside"], hand["Leye_Outside"]
    swapped.write_text(json.dumps(hand))
    assert main(["register", str(head), str(take), "--landmarks", str(swapped), "-o", str(tmp_path / "m3.json")]) == 2
    assert "left and right swapped" in capsys.readouterr().err and not (tmp_path / "m3.json").exists()
