"""The driver registry and its one protocol: every driver drives, holds anchors at rest, says whether it solves gaps."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.drivers import DEFAULT_DRIVER, AnchoredBaseline, driver_names, driver_spec, make_driver


@pytest.mark.parametrize("name", driver_names())
def test_every_driver_follows_the_protocol_and_holds_its_anchors(face_model, name):
    mesh, markers = face_model.mesh(), face_model.landmarks
    anchors = np.setdiff1d(np.arange(0, mesh.n_vertices, 997), markers)[:6]
    driver = make_driver(name, mesh, markers, anchors=anchors)
    y = face_model.neutral[markers] + np.array([0.0, 0.2, 0.0])
    out = np.empty((2, mesh.n_vertices, 3), dtype=np.float32 if getattr(driver, "dtype", None) == np.float32
                   else np.float64)
    driven = driver.drive(np.stack([y, y]), missing="error", out=out)
    assert driven is out and driver.n_markers == len(markers) and len(driver.anchors) == len(anchors)
    np.testing.assert_allclose(driven[0][anchors], mesh.vertices[anchors], atol=0.02)  # held (soft for some)
    gappy = y.copy()
    gappy[0] = np.nan
    if driver.solves_missing:
        assert np.isfinite(driver.drive(gappy, missing="solve")).all()
    else:
        with pytest.raises(fd.FaceDriveError, match=f"{name} cannot solve frames with missing markers"):
            driver.drive(gappy, missing="solve")


def test_the_registry_names_and_refuses():
    assert driver_spec("ltsa").name == DEFAULT_DRIVER and driver_spec("sslpa-lle").parameters
    assert not driver_spec("rbf").parameters and isinstance(driver_spec("rbf").help, str)
    with pytest.raises(fd.FaceDriveError, match="method must be one of sslpa-ltsa"):
        driver_spec("pca")


def test_a_baseline_without_anchors_is_the_baseline(face_model):
    from facedrive.baselines import RBFDriver

    mesh, markers = face_model.mesh(), face_model.landmarks
    wrapped = AnchoredBaseline(RBFDriver, mesh, markers)
    y = face_model.neutral[markers] + 0.1
    np.testing.assert_array_equal(wrapped.drive(y), RBFDriver(mesh, markers).drive(y))
