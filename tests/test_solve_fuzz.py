"""Fuzzing FaceDriver on random small meshes: a pure translation of every marker must give
exactly that translation, or the set-up must refuse with a FaceDriveError (issue 12)."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd

hypothesis = pytest.importorskip("hypothesis", reason="hypothesis is not installed (pip install facedrive[test])")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def _random_mesh(kind, nx, ny, seed):
    rng = np.random.default_rng(seed)
    if kind == "soup":  # random triangles over random points: odd connectivity, slivers, repeats
        n = nx * ny
        v = rng.standard_normal((n, 3))
        faces = np.array([rng.choice(n, 3, replace=False) for _ in range(max(1, n // 2))])
        used = np.unique(faces)
        remap = np.full(n, -1)
        remap[used] = np.arange(len(used))
        return fd.Mesh(v[used], remap[faces])
    xs, ys = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    v = np.stack([xs.ravel(), ys.ravel(), 0.3 * rng.standard_normal(nx * ny)], axis=1) * rng.uniform(0.01, 100)
    idx = np.arange(nx * ny).reshape(ny, nx)
    quads = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], axis=-1).reshape(-1, 4)
    faces = quads if kind == "quad" else np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return fd.Mesh(v, faces)


@settings(max_examples=250, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(["quad", "tri", "soup"]),
    nx=st.integers(2, 6), ny=st.integers(2, 5), seed=st.integers(0, 2**16),
    marker_fraction=st.floats(0.0, 1.0),
    method=st.sampled_from(fd.METHODS), dim=st.sampled_from([1, 2, 3]),
    beta=st.sampled_from([0.1, 10.0, 1e4, np.inf]),
    patches=st.sampled_from(["one-ring", "face-ring"]),
    formulation=st.sampled_from(fd.FORMULATIONS),
    operator=st.booleans(),
)
def test_translation_of_every_marker_is_exact_or_refused(kind, nx, ny, seed, marker_fraction, method, dim, beta,
                                                         patches, formulation, operator):
    mesh = _random_mesh(kind, nx, ny, seed)
    rng = np.random.default_rng(seed + 1)
    m = max(1, int(round(marker_fraction * mesh.n_vertices)))
    markers = rng.choice(mesh.n_vertices, m, replace=False)
    try:
        drv = fd.FaceDriver(mesh, markers, method=method, dim=dim, beta=beta, patches=patches,
                            formulation=formulation, operator=operator, unlabelled="keep")
    except fd.FaceDriveError:
        return
    shift = rng.standard_normal(3) * np.ptp(mesh.vertices)
    rest = drv.drive(mesh.vertices[markers])
    driven = drv.drive(mesh.vertices[markers] + shift)
    expected = rest + np.where(drv._active[:, None], shift, 0.0)  # unlabelled parts are kept
    size = np.abs(shift).max() + np.ptp(mesh.vertices)
    assert np.isfinite(driven).all()
    np.testing.assert_allclose(driven, expected, rtol=0, atol=1e-8 * size)
