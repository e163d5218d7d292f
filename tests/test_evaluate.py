"""Leave-one-marker-out evaluation and the ``facedrive evaluate`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from facedrive.cli import main
from facedrive.evaluate import leave_one_out
from facedrive.motion import SurfacePoint, Take, write_take


def _jaw_take(face_model, markers):
    weights = np.zeros((6, len(face_model.expression_names)))
    weights[:, face_model.expression_names.index("jawOpen")] = np.linspace(0, 1, 6)
    frames = face_model.neutral + np.tensordot(weights, face_model.expressions, axes=1)
    return frames, Take(frames[:, markers], [f"m{i}" for i in markers], 30.0, units="cm")


@pytest.mark.parametrize("method", ["rbf", "sslpa-ltsa"])
def test_left_out_markers_are_predicted_better_than_standing_still(face_model, method):
    markers = np.unique(face_model.landmarks[::5])  # 14 landmarks spread over the face
    frames, take = _jaw_take(face_model, markers)
    mapping = {f"m{i}": int(i) for i in markers}
    cv = leave_one_out(face_model.mesh(), take, mapping, method=method, frame_step=1, stabilise=False,
                       retarget=None, anchors="none", neutral_frames="0:1")
    still = np.sqrt(((frames[:, markers] - face_model.neutral[markers]) ** 2).sum(-1).mean(0))  # (m,)
    assert cv.errors.shape == (len(markers),) and np.isfinite(cv.errors).all()
    assert cv.rms < np.sqrt((still**2).mean())
    assert cv.rms > 0  # a left-out marker is predicted, not copied


def test_the_prior_reaches_the_left_out_drivers(sparse_face_model):
    """prior= goes to every left-out driver: with the take's own blendshape among the examples it predicts better
    (on the 620-vertex sparse face: a prior has no downdate, so this is one set-up per marker)."""
    markers = np.unique(sparse_face_model.landmarks[::5])
    _, take = _jaw_take(sparse_face_model, markers)
    mapping = {f"m{i}": int(i) for i in markers}
    options = dict(method="sslpa-ltsa", frame_step=1, stabilise=False, retarget=None, anchors="none",
                   neutral_frames="0:1")
    plain = leave_one_out(sparse_face_model.mesh(), take, mapping, **options)
    prior = leave_one_out(sparse_face_model.mesh(), take, mapping, prior=sparse_face_model.expressions[:30], **options)
    assert prior.rms < plain.rms


def test_surface_point_markers_are_measured_at_their_points(face_model):
    # a surface point at a polygon's first corner is that vertex: the same errors
    mesh = face_model.mesh()
    faces = np.arange(0, mesh.n_faces, 800)[:12]
    corners = mesh.faces[faces, 0]
    frames, take = _jaw_take(face_model, corners)
    size = mesh.faces.shape[1]
    points = {f"m{v}": SurfacePoint(int(f), (1.0,) + (0.0,) * (size - 1)) for f, v in zip(faces, corners, strict=True)}
    options = dict(method="rbf", frame_step=1, stabilise=False, retarget=None, anchors="none", neutral_frames="0:1")
    on_points = leave_one_out(mesh, take, points, **options)
    on_vertices = leave_one_out(mesh, take, {f"m{v}": int(v) for v in corners}, **options)
    np.testing.assert_allclose(on_points.errors, on_vertices.errors, rtol=1e-6, atol=1e-9)


def _evaluate_command(folder, face_model) -> list[str]:
    """``facedrive evaluate`` on a jaw take of every fifth landmark, written to ``folder`` (the method left out)."""
    from facedrive.mesh import save_mesh

    markers = np.unique(face_model.landmarks[::5])
    _, take = _jaw_take(face_model, markers)
    write_take(folder / "t.c3d", take)
    (folder / "map.json").write_text(json.dumps({f"m{i}": int(i) for i in markers}))
    save_mesh(folder / "head.obj", face_model.mesh())
    return ["evaluate", str(folder / "head.obj"), str(folder / "t.c3d"), "--map", str(folder / "map.json"),
            "--frame-step", "2", "--no-stabilise", "--scaling", "off", "--anchors", "none", "--neutral-frames", "0:1"]


def test_evaluate_command(tmp_path, face_model, capsys):
    args = _evaluate_command(tmp_path, face_model)
    assert main([*args, "--methods", "rbf"]) == 0
    assert "| rbf |" in capsys.readouterr().out
    assert main([*args, "--methods", "nope"]) == 2


@pytest.mark.parametrize("method", ["sslpa-ltsa", "sslpa-lle"])
def test_one_set_up_equals_one_set_up_per_marker(sparse_face_model, method):
    markers = np.unique(sparse_face_model.landmarks[::5])
    _, take = _jaw_take(sparse_face_model, markers)
    rng = np.random.default_rng(0)
    take = Take(take.positions + rng.normal(scale=0.02, size=take.positions.shape), take.marker_names, 30.0,
                units="cm")
    mapping = {f"m{i}": int(i) for i in markers}
    options = dict(method=method, frame_step=1, stabilise=False, retarget=None, neutral_frames="0:1",
                   dtype="float64")
    notes = []
    fast = leave_one_out(sparse_face_model.mesh(), take, mapping, note=notes.append, **options)
    slow = leave_one_out(sparse_face_model.mesh(), take, mapping, downdate=False, note=notes.append, **options)
    assert fast.fast and not slow.fast
    assert len(notes) == 1 and "once per marker" in notes[0]  # only the slow path says so
    np.testing.assert_allclose(fast.errors, slow.errors, rtol=1e-9, atol=1e-12)


def test_evaluate_says_when_it_falls_back(tmp_path, face_model, capsys):
    args = _evaluate_command(tmp_path, face_model)
    assert main([*args, "--methods", "sslpa-ltsa,rbf"]) == 0
    captured = capsys.readouterr()
    assert "| sslpa-ltsa |" in captured.out and "| rbf |" in captured.out
    assert "rbf: it has no exact downdate" in captured.err and "sslpa-ltsa:" not in captured.err
