"""Rig fit: bounded weights for every frame in one batched solve, named targets, weights CSV."""

from __future__ import annotations

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.export import Rig, fit_rig, load_rig, write_weights_csv


@pytest.fixture(scope="module")
def ict_rig(face_model):
    return Rig(tuple(face_model.expression_names), face_model.expressions)


def test_weights_inside_the_box_are_recovered(face_model, ict_rig):
    rng = np.random.default_rng(0)
    weights = rng.uniform(0.0, 1.0, (20, len(ict_rig.names))) * (rng.uniform(size=(20, 53)) < 0.3)
    frames = face_model.neutral + np.tensordot(weights, face_model.expressions, axes=1)
    fit = fit_rig(ict_rig, face_model.mesh(), frames)
    # ICT's left/right shapes are nearly collinear: the weights are the loosest part of the fit
    np.testing.assert_allclose(fit.weights, weights, atol=2e-3)
    assert fit.rms_error < 1e-4 and fit.optimality <= 1e-6


def test_the_batched_solve_matches_a_per_frame_bounded_least_squares(face_model, ict_rig):
    from scipy.optimize import lsq_linear

    rng = np.random.default_rng(1)
    # weights outside [0, 1] and noise: the bounds are active
    weights = rng.uniform(-0.5, 1.5, (6, 53))
    frames = face_model.neutral + np.tensordot(weights, face_model.expressions, axes=1)
    frames += rng.normal(0.0, 0.02, frames.shape)
    fit = fit_rig(ict_rig, face_model.mesh(), frames)
    assert fit.weights.min() >= 0.0 and fit.weights.max() <= 1.0
    basis = face_model.expressions.reshape(53, -1).T
    for f in range(len(frames)):
        target = (frames[f] - face_model.neutral).ravel()
        reference = lsq_linear(basis, target, bounds=(0.0, 1.0), tol=1e-12).x
        cost = np.sum((basis @ fit.weights[f] - target) ** 2)
        best = np.sum((basis @ reference - target) ** 2)
        assert cost <= best * (1 + 1e-6)
    distance = np.linalg.norm(fit.weights @ face_model.expressions.reshape(53, -1) - (frames - face_model.neutral)
                              .reshape(len(frames), -1), axis=1) / np.sqrt(face_model.n_vertices)
    np.testing.assert_allclose(fit.rms_per_frame, distance, rtol=1e-9)


def test_rig_files_are_checked(tmp_path, grid):
    n = grid.n_vertices
    np.savez(tmp_path / "good.npz", names=["a", "b"], deltas=np.ones((2, n, 3)))
    assert load_rig(tmp_path / "good.npz", n).names == ("a", "b")
    cases = {
        "short.npz": ({"names": ["a"], "deltas": np.ones((1, n - 1, 3))}, "shape"),
        "names.npz": ({"names": ["a", "b", "c"], "deltas": np.ones((2, n, 3))}, "3 names for 2 shapes"),
        "twice.npz": ({"names": ["a", "a"], "deltas": np.ones((2, n, 3))}, "more than once"),
        "still.npz": ({"names": ["a", "b"], "deltas": np.stack([np.ones((n, 3)), np.zeros((n, 3))])},
                      "moves no vertex"),
        "nan.npz": ({"names": ["a"], "deltas": np.full((1, n, 3), np.nan)}, "NaN"),
        "nonames.npz": ({"deltas": np.ones((1, n, 3))}, "names"),
    }
    for name, (arrays, match) in cases.items():
        np.savez(tmp_path / name, **arrays)
        with pytest.raises(FaceDriveError, match=match):
            load_rig(tmp_path / name, n)
    with pytest.raises(FaceDriveError, match="--rig .*no such file"):
        load_rig(tmp_path / "missing.npz", n)


def test_weights_csv_has_one_row_a_frame_and_quoted_names(tmp_path, grid):
    rig = Rig(("jaw, open", "smile"), np.stack([np.ones((grid.n_vertices, 3)), -np.ones((grid.n_vertices, 3))]))
    frames = grid.vertices + np.linspace(0, 0.5, 4)[:, None, None]
    fit = fit_rig(rig, grid, frames)
    path = write_weights_csv(tmp_path / "w.csv", fit, 25.0)
    lines = path.read_text().splitlines()
    assert lines[0] == 'frame,time_s,"jaw, open",smile' and len(lines) == 5
    assert lines[2].startswith("1,0.040000,")
    with pytest.raises(FaceDriveError, match="must end in .csv"):
        write_weights_csv(tmp_path / "w.txt", fit, 25.0)
