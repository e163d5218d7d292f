"""The heat-method geodesic distance: libigl's result, components, loose vertices, one factorisation for many calls."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.geodesic import HeatGeodesics, heat_distance


@pytest.mark.parametrize("sources", ["landmarks", "one", "many"])
def test_heat_distance_equals_libigls_heat_method(face_model, sources):
    import igl

    mesh = face_model.mesh()
    V, F = mesh.vertices, mesh.triangles()
    src = {"landmarks": face_model.landmarks, "one": np.array([5]), "many": np.arange(0, mesh.n_vertices, 7)}[sources]
    data = igl.HeatGeodesicsData()
    igl.heat_geodesics_precompute(V, F, data)
    np.testing.assert_allclose(heat_distance(V, F, src), igl.heat_geodesics_solve(data, src.astype(np.int64)),
                               rtol=0, atol=1e-9)


def test_heat_distance_on_several_components_and_a_loose_vertex(face_model):
    mesh = face_model.mesh()
    V, F, n = mesh.vertices, mesh.triangles(), mesh.n_vertices
    both = fd.Mesh(np.concatenate([V, V + 100.0, [[0.0, 0.0, 500.0]]]), np.concatenate([F, F + n]))
    alone = heat_distance(V, F, face_model.landmarks)
    one_side = heat_distance(both.vertices, both.faces, face_model.landmarks)
    np.testing.assert_allclose(one_side[:n], alone, atol=1e-9)
    assert np.isinf(one_side[n:]).all()  # no source on the copy, and the loose vertex is on no surface
    two_sides = heat_distance(both.vertices, both.faces, np.concatenate([face_model.landmarks, face_model.landmarks + n]))
    np.testing.assert_allclose(two_sides[n:2 * n], alone, atol=1e-9)


def test_one_solver_answers_many_source_sets_as_the_one_shot_call(face_model):
    mesh = face_model.mesh()
    solver = HeatGeodesics(mesh.vertices, mesh.triangles())
    for sources in (face_model.landmarks, np.array([7]), np.arange(0, mesh.n_vertices, 97)):
        np.testing.assert_allclose(solver.distance(sources), heat_distance(mesh.vertices, mesh.triangles(), sources),
                                   rtol=0, atol=1e-12)
    with pytest.raises(fd.FaceDriveError, match="sources"):
        solver.distance([mesh.n_vertices])
