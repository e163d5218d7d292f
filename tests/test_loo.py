"""Fast leave-one-marker-out prediction (facedrive.loo) against one set-up per left-out marker.

The exactness checks run on the paper's sparse ICT face (620 vertices, the same landmarks and blendshapes): the
reference is one set-up per left-out marker, which on the 11,248-vertex face costs seconds per case. One case
runs on the full face too.
"""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.errors import FaceDriveError
from facedrive.loo import LeaveOneOut, predict_left_out
from facedrive.surface_points import SurfacePoints


def _reference(mesh, markers, options, y):
    """Marker j of every frame predicted by a driver set up without marker j (the definition)."""
    m = y.shape[1]
    out = np.full(y.shape, np.nan)
    for j in range(m):
        others = np.arange(m) != j
        if isinstance(markers, SurfacePoints):
            reduced = SurfacePoints(markers.faces[others], markers.weights[others])
            weights = fd.FaceDriver(mesh, markers, operator=False, **options).constraint_matrix[j].toarray()[0]
        else:
            reduced = markers[others]
        driven = fd.FaceDriver(mesh, reduced, **options).drive(y[:, others], missing="solve")
        out[:, j] = driven[:, markers[j]] if not isinstance(markers, SurfacePoints) else np.einsum(
            "n,fnc->fc", weights, driven)
    return out


def _layout(model):
    markers = np.unique(model.landmarks[::4])  # 17 landmarks over the face
    rng = np.random.default_rng(1)
    frames = model.neutral + model.expressions[:3]
    return markers, frames, rng


@pytest.fixture(scope="module")
def layout(sparse_face_model):
    return _layout(sparse_face_model)


def _check_against_one_set_up_per_marker(model, markers, frames, rng, options):
    mesh = model.mesh()
    options = dict(options, dtype="float64")
    if options.get("anchors") == "some":  # about 8 static vertices that are not markers
        options["anchors"] = np.setdiff1d(np.arange(0, mesh.n_vertices, mesh.n_vertices // 8), markers)
    y = frames[:, markers] + rng.normal(scale=0.05, size=(3, len(markers), 3))
    predicted = LeaveOneOut(fd.FaceDriver(mesh, markers, **options)).predict(y)
    np.testing.assert_allclose(predicted, _reference(mesh, markers, options, y), atol=1e-10)
    assert not np.allclose(predicted, y, atol=1e-3)  # predicted, not copied


@pytest.mark.parametrize("options", [
    {}, {"formulation": "absolute"}, {"beta": np.inf}, {"anchors": "some"}, {"beta": np.inf, "anchors": "some"},
    {"method": "lle"},
])
def test_predictions_equal_one_set_up_per_marker(sparse_face_model, layout, options):
    _check_against_one_set_up_per_marker(sparse_face_model, *layout, options)


def test_predictions_equal_one_set_up_per_marker_on_the_full_face(face_model):
    _check_against_one_set_up_per_marker(face_model, *_layout(face_model), {})


@pytest.mark.parametrize("beta", [10.0, np.inf])
def test_surface_points_are_a_rank_one_downdate_too(sparse_face_model, layout, beta):
    markers, frames, rng = layout
    mesh = sparse_face_model.mesh()
    points = SurfacePoints.from_vertices(markers, mesh)
    weights = rng.random(points.weights.shape) + 0.2
    points = SurfacePoints(points.faces, weights / weights.sum(axis=1, keepdims=True))
    driver = fd.FaceDriver(mesh, points, beta=beta, dtype="float64")
    y = np.stack([driver.constraint_matrix @ f for f in frames]) + rng.normal(scale=0.05, size=(3, len(markers), 3))
    np.testing.assert_allclose(LeaveOneOut(driver).predict(y),
                               _reference(mesh, points, {"beta": beta, "dtype": "float64"}, y), atol=1e-10)


def test_missing_markers_are_left_out_of_every_prediction(sparse_face_model, layout):
    markers, frames, rng = layout
    mesh = sparse_face_model.mesh()
    y = frames[:, markers] + rng.normal(scale=0.05, size=(3, len(markers), 3))
    y[1, 3] = np.nan
    y[2, [0, 7]] = np.nan
    driver = fd.FaceDriver(mesh, markers, dtype="float64")
    predicted = predict_left_out(driver, y)
    for f, gone in ((1, [3]), (2, [0, 7])):
        kept = np.setdiff1d(np.arange(len(markers)), gone)
        reference = _reference(mesh, markers[kept], {"dtype": "float64"}, y[f : f + 1, kept])[0]
        np.testing.assert_allclose(predicted[f, kept], reference, atol=1e-10)
        # a missing marker is predicted from every marker the frame has: the driven face's point
        np.testing.assert_allclose(predicted[f, gone], driver.drive(y[f], missing="solve")[markers[gone]], atol=1e-10)


def test_a_batch_equals_its_frames_and_float32_is_close(sparse_face_model, layout):
    markers, frames, rng = layout
    mesh = sparse_face_model.mesh()
    y = frames[:, markers] + rng.normal(scale=0.05, size=(3, len(markers), 3))
    exact = LeaveOneOut(fd.FaceDriver(mesh, markers, dtype="float64"))
    batch = exact.predict(y)
    np.testing.assert_allclose(np.stack([exact.predict(f) for f in y]), batch, atol=1e-12)
    rough = LeaveOneOut(fd.FaceDriver(mesh, markers, dtype="float32")).predict(y)
    assert np.abs(rough - batch).max() < 1e-4 * np.ptp(mesh.vertices)


def test_unpredictable_markers_and_frames_are_nan(sparse_face_model):
    mesh = sparse_face_model.mesh()
    # LTSA with d = 3 needs 4 non-coplanar labels: with 4 markers none can be left out
    markers = sparse_face_model.landmarks[[0, 20, 40, 60]]
    driver = fd.FaceDriver(mesh, markers, dim=3, dtype="float64")
    loo = LeaveOneOut(driver)
    assert loo.unpredictable.all()
    assert np.isnan(loo.predict(sparse_face_model.neutral[markers])).all()


def test_bad_input_is_refused(sparse_face_model, layout):
    markers, frames, _ = layout
    driver = fd.FaceDriver(sparse_face_model.mesh(), markers)
    loo = LeaveOneOut(driver)
    with pytest.raises(FaceDriveError, match="expected shape"):
        loo.predict(np.zeros((2, 3)))
    with pytest.raises(FaceDriveError, match="infinite"):
        loo.predict(np.full((len(markers), 3), np.inf))
    with pytest.raises(FaceDriveError, match="FaceDriver"):
        LeaveOneOut(object())


@pytest.mark.parametrize("kind", ["vertex", "surface", "hard", "anchors"])
def test_prior_left_out_equals_a_prior_refitted_without_each_marker(kind):
    """prior_left_out against the definition: a driver set up without marker j, its prior fitted with that lambda."""
    from facedrive.loo import prior_left_out
    from facedrive.prior import LearnedPrior
    from tests.helpers import quad_grid

    mesh = quad_grid(9, 8)
    rng = np.random.default_rng(1)
    n, x = mesh.n_vertices, mesh.vertices
    training = 0.05 * np.stack([np.stack([np.sin(a * x[:, 0] + b), np.cos(c * x[:, 1]), e * x[:, 0] * x[:, 1]], 1)
                                for a, b, c, e in rng.normal(size=(6, 4))])
    m = 12
    markers = (SurfacePoints.on_triangles(mesh, rng.choice(len(mesh.triangles()), m, replace=False),
                                          rng.dirichlet(np.ones(3), m)) if kind == "surface"
               else rng.choice(n, m, replace=False))
    options = {"dtype": "float64", **({"beta": np.inf} if kind == "hard" else {})}
    if kind == "anchors":
        options["anchors"] = np.setdiff1d(rng.choice(n, 5, replace=False), markers)
    driver = fd.FaceDriver(mesh, markers, **options)
    S = driver.constraint_matrix
    shapes = (S @ training.transpose(1, 0, 2).reshape(n, -1)).reshape(m, len(training), 3).transpose(1, 0, 2)
    y = S @ x + np.einsum("ft,tmc->fmc", rng.normal(size=(4, len(training))), shapes) \
        + 0.01 * rng.normal(size=(4, m, 3))
    lam = 1e-3
    fast = prior_left_out(driver, training, y, lambdas=[lam, np.inf])
    reference = np.zeros_like(y)
    for j in range(m):
        others = np.arange(m) != j
        reduced = SurfacePoints(markers.faces[others], markers.weights[others]) if kind == "surface" \
            else markers[others]
        drv = fd.FaceDriver(mesh, reduced, **options)
        drv.prior = LearnedPrior.for_driver(drv, training, lambdas=(lam,))
        driven = drv.drive(y[:, others])
        reference[:, j] = np.einsum("n,fnc->fc", S[j].toarray()[0], driven)
    np.testing.assert_allclose(fast[lam], reference, atol=1e-10)
    np.testing.assert_allclose(fast[np.inf], LeaveOneOut(driver).predict(y), atol=1e-12)
    assert np.abs(fast[lam] - fast[np.inf]).max() > 1e-4  # the prior does change the predictions


def test_prior_left_out_refusals():
    from facedrive.datasets import load_face_model
    from facedrive.loo import prior_left_out

    model = load_face_model()
    driver = fd.FaceDriver(model.mesh(), model.landmarks[:10])
    y = model.neutral[model.landmarks[:10]][None]
    with pytest.raises(FaceDriveError, match="positions"):
        prior_left_out(driver, model.expressions[:3], y[0])
    with pytest.raises(FaceDriveError, match="lambdas"):
        prior_left_out(driver, model.expressions[:3], y, lambdas=[0.0])
    with pytest.raises(FaceDriveError, match="prior"):
        prior_left_out(driver, model.expressions[:3, :5], y)
