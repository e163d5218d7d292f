"""The sparse / mediate / dense ICT faces: counts, exact shape transfer, mesh soundness, cache."""

from __future__ import annotations

import numpy as np
import pytest

from facedrive.datasets import (
    RESOLUTIONS,
    check_triangle_mesh,
    decimate_face_model,
    load_decimation,
    load_face_model,
    load_resolution,
)
from facedrive.datasets import resolutions as res
from facedrive.errors import FaceDriveError
from facedrive.mesh import triangulate, vertex_normals

LEVELS = ("sparse", "mediate", "dense")


@pytest.mark.parametrize("name", LEVELS)
def test_vertex_counts_hit_the_paper_targets(decimations, name):
    d = decimations[name]
    assert d.model.n_vertices == RESOLUTIONS[name]
    assert RESOLUTIONS[name] == {"sparse": 620, "mediate": 3220, "dense": 6174}[name]
    assert d.model.faces.shape[1] == 3
    assert d.build_seconds > 0


@pytest.mark.parametrize("name", LEVELS)
def test_transfer_matrix_is_a_barycentric_embedding(decimations, full_model, name):
    d = decimations[name]
    t = d.transfer
    assert t.shape == (RESOLUTIONS[name], full_model.n_vertices)
    np.testing.assert_allclose(np.asarray(t.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert (t.data >= 0).all()
    # vertices are kept from the full mesh: the neutral is reproduced exactly
    assert np.abs(t @ full_model.neutral - d.model.neutral).max() < 1e-12
    assert len(np.unique(d.full_vertices)) == len(d.full_vertices)


@pytest.mark.parametrize("name", LEVELS)
def test_every_mode_and_blendshape_is_carried_by_the_same_matrix(decimations, full_model, name):
    d = decimations[name]
    t = d.transfer
    for i in (0, 7, len(full_model.identities) - 1):
        np.testing.assert_array_equal(t @ full_model.identities[i].astype(np.float64), d.model.identities[i])
    for j in range(len(full_model.expressions)):
        np.testing.assert_array_equal(t @ full_model.expressions[j].astype(np.float64), d.model.expressions[j])
    np.testing.assert_array_equal(d.transfer_shape(full_model.expressions), d.model.expressions)
    rng = np.random.default_rng(3)
    a, b = rng.standard_normal(20), rng.uniform(0, 1, 53)
    np.testing.assert_allclose(d.model.face(a, b), t @ full_model.face(a, b), atol=1e-9)
    assert d.model.expression_names == full_model.expression_names


@pytest.mark.parametrize("name", LEVELS)
def test_decimated_mesh_is_one_sound_surface_with_its_openings(decimations, full_model, name):
    d = decimations[name]
    report = check_triangle_mesh(d.model.neutral, d.model.faces)
    assert report["components"] == 1
    assert report["edge_manifold"] and report["vertex_manifold"]
    assert report["min_area"] > 0
    assert report["duplicate_faces"] == 0 and report["unused_vertices"] == 0
    # neck, mouth and both eyes stay open, none shrunk below min_loop
    loops = report["boundary_loops"]
    assert len(loops) == 4 and min(loops) >= res._DEFAULTS["min_loop"]
    # the smallest angles are the full mesh's own slivers at the mouth corners (kept with the landmarks)
    full_report = check_triangle_mesh(full_model.neutral, triangulate(full_model.faces))
    assert report["min_angle_deg"] >= full_report["min_angle_deg"] - 1e-9


def test_mouth_opening_is_kept(decimations, full_model):
    import igl

    full_loops = [np.array(loop) for loop in igl.boundary_loop_all(triangulate(full_model.faces))]
    mouth = max((loop for loop in full_loops), key=lambda loop: full_model.neutral[loop, 2].mean())
    mouth_centre = full_model.neutral[mouth].mean(axis=0)
    for d in decimations.values():
        loops = [np.array(loop) for loop in igl.boundary_loop_all(d.model.faces)]
        # every decimated boundary vertex is a full-mesh boundary vertex; one loop is the mouth's
        low_mouth = [loop for loop in loops if np.isin(d.full_vertices[loop], mouth).all()]
        assert len(low_mouth) == 1
        centre = d.model.neutral[low_mouth[0]].mean(axis=0)
        assert np.linalg.norm(centre - mouth_centre) < 0.5


@pytest.mark.parametrize("name, max_dev", [("sparse", 1.0), ("mediate", 0.4), ("dense", 0.2)])
def test_decimated_surface_stays_close_and_unflipped(decimations, full_model, name, max_dev):
    import igl

    d = decimations[name]
    sq, _, _ = igl.point_mesh_squared_distance(full_model.neutral, d.model.neutral, d.model.faces)
    assert np.sqrt(sq.max()) < max_dev
    normals = vertex_normals(full_model.neutral, triangulate(full_model.faces))
    v, f = d.model.neutral, d.model.faces
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    along = (n * normals[d.full_vertices][f].sum(axis=1)).sum(axis=1)
    # the full mesh itself has 4 such triangles, tucked into the mouth corners
    assert (along < 0).sum() <= 4


def test_landmarks_survive_and_resolutions_are_nested(decimations, full_model):
    for d in decimations.values():
        assert (d.model.landmarks >= 0).all()
        np.testing.assert_array_equal(d.model.neutral[d.model.landmarks], full_model.neutral[full_model.landmarks])
    sparse, mediate, dense = (set(decimations[n].full_vertices.tolist()) for n in LEVELS)
    assert sparse <= mediate <= dense


def test_density_follows_the_face(decimations):
    # the face area is vertices 0..9408 of the skin (ICT documentation); it keeps most vertices
    for d in decimations.values():
        assert np.mean(d.full_vertices < 9409) > 0.6


def test_cache_round_trip_gives_identical_arrays(decimations, resolution_cache):
    files = list(resolution_cache.glob("ict-resolutions-*.npz"))
    assert len(files) == 1
    for name in LEVELS:
        again = load_decimation(name, cache_dir=resolution_cache)
        first = decimations[name]
        np.testing.assert_array_equal(again.full_vertices, first.full_vertices)
        np.testing.assert_array_equal(again.model.faces, first.model.faces)
        np.testing.assert_array_equal(again.model.neutral, first.model.neutral)
        np.testing.assert_array_equal(again.model.expressions, first.model.expressions)
        assert again.build_seconds == first.build_seconds
    model = load_resolution("sparse", cache_dir=resolution_cache)
    np.testing.assert_array_equal(model.neutral, decimations["sparse"].model.neutral)
    assert list(resolution_cache.glob(".*")) == []  # no temporary file left behind


def test_damaged_or_stale_cache_is_rejected(tmp_path, full_model):
    key = res._cache_key(full_model, [6174, 3220, 620], dict(res._DEFAULTS))
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"not a zip file")
    assert res._read_cache(bad, full_model, key) is None
    stale = tmp_path / "stale.npz"
    np.savez(stale, key=np.array("something else"))
    assert res._read_cache(stale, full_model, key) is None


def test_cache_key_depends_on_inputs_and_parameters(full_model):
    params = dict(res._DEFAULTS)
    key = res._cache_key(full_model, [6174, 3220, 620], params)
    assert key == res._cache_key(full_model, [6174, 3220, 620], dict(params))
    assert key != res._cache_key(full_model, [6174, 3220, 621], params)
    assert key != res._cache_key(full_model, [6174, 3220, 620], {**params, "motion_gain": 1.0})
    moved = type(full_model)(**{**full_model.__dict__, "neutral": full_model.neutral + 1e-9})
    assert key != res._cache_key(moved, [6174, 3220, 620], params)


def test_default_cache_dir_reads_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("FACEDRIVE_CACHE", str(tmp_path / "c"))
    assert res.default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("FACEDRIVE_CACHE")
    assert res.default_cache_dir().parts[-2:] == (".cache", "facedrive")


def test_decimation_is_deterministic(full_model, decimations):
    # a fresh run to 6,174 retraces the first leg of the cached three-level sequence exactly
    fresh = decimate_face_model(full_model, RESOLUTIONS["dense"])
    np.testing.assert_array_equal(fresh.full_vertices, decimations["dense"].full_vertices)
    np.testing.assert_array_equal(fresh.model.faces, decimations["dense"].model.faces)
    assert fresh.name == "custom"


def test_full_is_the_bundled_model():
    d = load_decimation("full")
    assert d.model is load_face_model()
    assert d.transfer.shape == (11248, 11248)
    assert load_resolution("full").n_vertices == RESOLUTIONS["full"]


def test_bad_arguments_raise(full_model):
    with pytest.raises(FaceDriveError, match="resolution must be one of .*got 'coarse'"):
        load_resolution("coarse")
    with pytest.raises(FaceDriveError, match="n_vertices"):
        decimate_face_model(full_model, 3)
    with pytest.raises(FaceDriveError, match="n_vertices"):
        decimate_face_model(full_model, 20000)
    with pytest.raises(FaceDriveError, match="min_loop"):
        decimate_face_model(full_model, 9000, min_loop=2)
    d = load_decimation("full")
    with pytest.raises(FaceDriveError, match="full_shape"):
        d.transfer_shape(np.zeros((10, 3)))


def test_check_triangle_mesh_on_a_known_mesh():
    # a unit square as two triangles: one loop of 4, one component
    v = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    report = check_triangle_mesh(v, f)
    assert report["boundary_loops"] == [4] and report["components"] == 1
    assert report["min_area"] == pytest.approx(0.5)
    assert report["min_angle_deg"] == pytest.approx(45.0)
