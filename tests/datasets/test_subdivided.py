"""Subdivided ICT heads (issue 10): sizes, exact ground truth through the subdivision, the cache."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.datasets import sample_pair, subdivided_head
from facedrive.datasets import subdivided as sub


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("subdivided")


def test_each_level_quadruples_the_faces_and_keeps_the_original_vertices_first(cache, face_model):
    coarse = subdivided_head(0, cache_dir=cache)
    fine = subdivided_head(2, cache_dir=cache)
    assert coarse.n_vertices == face_model.n_vertices and fine.faces.shape[0] == 16 * coarse.faces.shape[0]
    x = fine.lift(face_model.neutral)
    np.testing.assert_array_equal(x[: face_model.n_vertices], face_model.neutral)
    # every subdivision row is a convex combination, so the head keeps its bounding box
    assert np.allclose(fine.subdivision.sum(axis=1), 1.0)
    assert (x.min(axis=0) >= face_model.neutral.min(axis=0) - 1e-12).all()


def test_the_lifted_head_is_igl_upsample_of_the_same_face(cache, face_model):
    import igl

    head = subdivided_head(2, cache_dir=cache)
    pair = sample_pair(face_model, seed=3)
    expected, faces = igl.upsample(pair.target, fd.mesh.triangulate(face_model.faces), 2)
    np.testing.assert_allclose(head.lift(pair.target), expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(head.faces, faces)


def test_the_subdivided_surface_is_as_sound_as_the_skin(cache, face_model):
    from facedrive.datasets import check_triangle_mesh

    skin = check_triangle_mesh(face_model.neutral, fd.mesh.triangulate(face_model.faces))
    head = subdivided_head(1, cache_dir=cache)
    fine = check_triangle_mesh(head.mesh().vertices, head.faces)
    assert fine["edge_manifold"] and fine["vertex_manifold"] and fine["components"] == skin["components"]
    assert fine["boundary_loops"] == [2 * n for n in skin["boundary_loops"]]  # each boundary edge split in two
    assert fine["min_angle_deg"] == pytest.approx(skin["min_angle_deg"])  # midpoint triangles are similar
    assert fine["unused_vertices"] == fine["duplicate_faces"] == 0


def test_the_cache_is_reused_and_a_damaged_one_rebuilt(cache, monkeypatch):
    first = subdivided_head(1, cache_dir=cache)
    [path] = (cache / "subdivided").glob("ict-skin-1x-*.npz")
    monkeypatch.setattr(sub, "_subdivide", lambda *a: pytest.fail("the cache was not used"))
    again = subdivided_head(1, cache_dir=cache)
    assert (again.subdivision != first.subdivision).nnz == 0
    monkeypatch.undo()
    path.write_bytes(b"damaged")
    rebuilt = subdivided_head(1, cache_dir=cache)
    assert (rebuilt.subdivision != first.subdivision).nnz == 0


@pytest.mark.parametrize("levels", [-1, 5, 1.0, True])
def test_bad_levels_are_refused(levels):
    with pytest.raises(fd.FaceDriveError, match="levels"):
        subdivided_head(levels)
