"""The learned prior: its cross-validation algebra, its affine form, and what it gains in and out of its subspace."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.prior import LearnedPrior, _absorb_weights, _basis, load_training, validated_training


def _driver(model, step):
    """The face driven by every step-th vertex (the sparse ICT face: properties that hold at any resolution)."""
    markers = np.arange(0, model.n_vertices, step)
    return fd.FaceDriver(model.mesh(), markers), markers


def _with_prior(driver, training, **options):
    """The driver with a prior fitted under chosen options (FaceDriver(prior=) uses the defaults)."""
    driver.prior = LearnedPrior.for_driver(driver, training, **options)
    return driver


def test_cross_validation_matches_a_direct_leave_one_out(sparse_face_model):
    """The expanded quadratic form of the CV equals refitting on each fold and measuring every vertex."""
    drv, markers = _driver(sparse_face_model, 7)
    K, _ = drv.affine_operator()
    training = sparse_face_model.expressions[:6].astype(np.float64)
    lams = (0.01, 1.0, float("inf"))
    prior = LearnedPrior.fit(K, markers, training, beta=drv.beta, lambdas=lams, folds=6)
    W = _absorb_weights(K, markers, drv.beta)
    for lam, row in zip(lams, prior.cv, strict=True):
        total = 0.0
        for t in range(6):
            others = np.delete(training, t, axis=0)
            y = training[t, markers]
            driven = K @ y
            if np.isfinite(lam):
                basis, scales = _basis(others)
                u_l = basis[:, markers].reshape(len(basis), -1)
                w3 = np.kron(W, np.eye(3))
                normal = u_l @ w3 @ u_l.T + lam * np.diag(1 / scales**2)
                a = np.linalg.solve(normal, u_l @ w3 @ y.ravel())
                subspace = np.tensordot(a, basis, axes=1)
                driven = driven + subspace - K @ subspace[markers]
            total += np.sum((driven - training[t]) ** 2)
        assert np.isclose(row["cv_rms"], np.sqrt(total / (6 * sparse_face_model.n_vertices)), rtol=1e-8)


def test_prior_is_one_fixed_affine_map(sparse_face_model):
    markers = np.arange(0, sparse_face_model.n_vertices, 5)
    prior = fd.FaceDriver(sparse_face_model.mesh(), markers, prior=sparse_face_model.expressions[:10])
    plain = fd.FaceDriver(sparse_face_model.mesh(), markers)
    _with_prior(prior, sparse_face_model.expressions[:10], lambdas=(0.1,))
    assert prior.prior.rank > 0
    rng = np.random.default_rng(0)
    y1 = sparse_face_model.neutral[markers] + 0.3 * rng.standard_normal((len(markers), 3))
    y2 = sparse_face_model.neutral[markers] + 0.3 * rng.standard_normal((len(markers), 3))
    mixed = prior.drive(0.25 * y1 + 0.75 * y2)
    assert np.allclose(mixed, 0.25 * prior.drive(y1) + 0.75 * prior.drive(y2))
    batch = prior.drive(np.stack([y1, y2]))
    assert np.allclose(batch[0], prior.drive(y1)) and np.allclose(batch[1], prior.drive(y2))
    assert np.allclose(prior.drive(sparse_face_model.neutral[markers]), sparse_face_model.neutral)  # rest stays at rest
    disp = y1 - sparse_face_model.neutral[markers]
    assert np.allclose(prior.drive(y1) - plain.drive(y1), prior.prior.correction(disp[None])[0])


def test_prior_works_with_missing_markers_and_float32(sparse_face_model):
    """A missing marker is imputed first, and the prior acts on the imputed displacements."""
    markers = np.arange(0, sparse_face_model.n_vertices, 5)
    training = sparse_face_model.expressions[:10]
    full = fd.FaceDriver(sparse_face_model.mesh(), markers[1:], prior=training)
    drv = fd.FaceDriver(sparse_face_model.mesh(), markers, prior=training, dtype="float32")
    y = sparse_face_model.neutral[markers] + sparse_face_model.expressions[12, markers]
    y[0] = np.nan
    got = drv.drive(y, missing="solve")
    assert np.isfinite(got).all()
    # the reduced driver differs in its prior (fitted on fewer markers), so only the SSLPA parts agree exactly
    assert fd.rms(got, sparse_face_model.neutral + sparse_face_model.expressions[12]) < 2 * fd.rms(
        full.drive(y[1:]), sparse_face_model.neutral + sparse_face_model.expressions[12])


def test_infinite_lambda_is_the_plain_driver(sparse_face_model):
    drv, markers = _driver(sparse_face_model, 5)
    y = sparse_face_model.neutral[markers] + sparse_face_model.expressions[5, markers]
    plain = drv.drive(y)
    _with_prior(drv, sparse_face_model.expressions[:4], lambdas=(float("inf"),))
    assert drv.prior.rank == 0
    assert np.array_equal(drv.drive(y), plain)


def test_prior_recovers_deformations_of_its_subspace(sparse_face_model):
    """A mix of training shapes is (almost) reproduced; plain SSLPA is far off with the same markers."""
    drv, markers = _driver(sparse_face_model, 8)
    training = sparse_face_model.expressions[:16].astype(np.float64)
    truth = sparse_face_model.neutral + np.tensordot(np.linspace(0.2, 0.9, 16), training, axes=1)
    plain = fd.rms(drv.drive(truth[markers]), truth)
    weak = _with_prior(fd.FaceDriver(sparse_face_model.mesh(), markers), training, lambdas=(1e-6,))  # trust the subspace
    assert fd.rms(weak.drive(truth[markers]), truth) < 0.05 * plain
    chosen = fd.FaceDriver(sparse_face_model.mesh(), markers, prior=training)  # lambda from CV
    assert fd.rms(chosen.drive(truth[markers]), truth) < plain


def test_cv_refuses_the_prior_when_training_is_unrelated_noise(sparse_face_model):
    """Rough random training fields do not predict each other: CV keeps (close to) the plain driver."""
    drv, markers = _driver(sparse_face_model, 5)
    noise = 0.05 * np.random.default_rng(0).standard_normal((8, sparse_face_model.n_vertices, 3))
    prior = fd.FaceDriver(sparse_face_model.mesh(), markers, prior=noise)
    errors = {row["lam"]: row["cv_rms"] for row in prior.prior.cv}
    assert errors[prior.prior.lam] <= errors[float("inf")]
    y = sparse_face_model.neutral[markers] + sparse_face_model.expressions[3, markers]
    assert fd.rms(prior.drive(y), drv.drive(y)) < 0.05 * fd.rms(drv.drive(y), sparse_face_model.neutral)


def test_load_training_from_npz_and_from_a_folder(tmp_path, face_model):
    from tests.helpers import quad_grid

    mesh = quad_grid()
    shapes = np.random.default_rng(0).normal(size=(3, mesh.n_vertices, 3))
    np.savez(tmp_path / "one.npz", whatever=shapes)
    assert np.allclose(load_training(tmp_path / "one.npz", mesh), shapes)
    np.savez(tmp_path / "two.npz", displacements=shapes, other=np.zeros(2))
    assert np.allclose(load_training(tmp_path / "two.npz", mesh), shapes)
    np.savez(tmp_path / "ambiguous.npz", a=shapes, b=shapes)
    with pytest.raises(fd.FaceDriveError, match="name the displacements"):
        load_training(tmp_path / "ambiguous.npz", mesh)
    folder = tmp_path / "meshes"
    folder.mkdir()
    for i, d in enumerate(shapes):
        fd.save_mesh(folder / f"shape_{i}.obj", mesh, mesh.vertices + d)
    assert np.allclose(load_training(folder, mesh), shapes, atol=1e-5)
    with pytest.raises(fd.FaceDriveError, match="vertices, the mesh has"):
        load_training(folder, fd.Mesh(mesh.vertices[:-8], mesh.faces[:-7]))
    with pytest.raises(fd.FaceDriveError, match="no such file"):
        load_training(tmp_path / "missing.npz", mesh)


def test_bad_training_is_refused(face_model):
    with pytest.raises(fd.FaceDriveError, match="NaN"):
        validated_training(np.full((2, 5, 3), np.nan), 5)
    drv, markers = _driver(face_model, 90)
    with pytest.raises(fd.FaceDriveError, match="at least 2 training shapes"):
        fd.FaceDriver(face_model.mesh(), markers, prior=face_model.expressions[:1])
    with pytest.raises(fd.FaceDriveError, match="prior: expected displacements of shape"):
        fd.FaceDriver(face_model.mesh(), markers, prior=face_model.expressions[:3, :100])
    with pytest.raises(fd.FaceDriveError, match="folds"):
        LearnedPrior.for_driver(drv, face_model.expressions[:3], folds=True)


def _surface_markers(face_model, step, seed=0):
    """Surface points inside every step-th polygon, random corner weights, and the same as one-hot vertex weights."""
    from facedrive.surface_points import SurfacePoints

    faces = np.arange(0, 11000, step)
    corners = (face_model.mesh().faces[faces] >= 0).sum(axis=1)
    weights = np.random.default_rng(seed).dirichlet(np.ones(4), size=len(faces))
    weights[corners == 3, 3] = 0.0
    weights /= weights.sum(axis=1, keepdims=True)
    one_hot = np.zeros_like(weights)
    one_hot[:, 0] = 1.0
    return SurfacePoints(faces, weights), SurfacePoints(faces, one_hot), face_model.mesh().faces[faces, 0]


def test_prior_with_surface_point_markers(face_model):
    """Through the rows of S: one-hot surface points are the vertex markers; real ones recover the subspace too."""
    points, at_corners, corner_vertices = _surface_markers(face_model, 130)
    training = face_model.expressions[:16].astype(np.float64)
    truth = face_model.neutral + np.tensordot(np.linspace(0.2, 0.9, 16), training, axes=1)
    mesh = face_model.mesh()
    as_vertices = fd.FaceDriver(mesh, corner_vertices, prior=training)
    as_points = fd.FaceDriver(mesh, at_corners, prior=training)
    np.testing.assert_allclose(as_points.drive(truth[corner_vertices]), as_vertices.drive(truth[corner_vertices]),
                               atol=1e-8)
    drv = fd.FaceDriver(mesh, points)
    targets = drv.constraint_matrix @ truth
    plain = fd.rms(drv.drive(targets), truth)
    weak = _with_prior(fd.FaceDriver(mesh, points), training, lambdas=(1e-6,))
    assert fd.rms(weak.drive(targets), truth) < 0.05 * plain
    chosen = fd.FaceDriver(mesh, points, prior=training)
    assert chosen.prior is not None and fd.rms(chosen.drive(targets), truth) < plain
