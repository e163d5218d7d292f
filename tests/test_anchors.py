"""Automatic anchors: far from every marker, none when the markers cover the mesh; files, lists and refusals."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.anchors import auto_anchors, resolve_anchors


def test_auto_anchors_lie_far_from_every_marker(face_model):
    mesh = face_model.mesh()
    choice = auto_anchors(mesh, face_model.landmarks)
    assert len(choice.vertices) >= 16 and choice.radius > 0
    gap = np.linalg.norm(mesh.vertices[choice.vertices][:, None] - mesh.vertices[face_model.landmarks][None], axis=-1)
    assert gap.min() > 0.5 * choice.radius  # geodesic >= Euclidean: far on the surface is far in space, roughly
    from facedrive.datasets.sampling import farthest_point_sample

    everywhere = farthest_point_sample(mesh.vertices, np.arange(mesh.n_vertices), np.array([0]), 300)
    assert len(auto_anchors(mesh, everywhere).vertices) == 0  # markers cover the mesh: no anchor


def test_resolve_anchors_reads_files_and_refuses_markers(face_model, tmp_path):
    mesh = face_model.mesh()
    assert len(resolve_anchors(mesh, "none", face_model.landmarks)) == 0
    chosen = []
    auto = resolve_anchors(mesh, "auto", face_model.landmarks, chosen.append)
    assert len(auto) >= 16 and not np.isin(auto, face_model.landmarks).any() and "anchors (auto)" in chosen[0]
    (tmp_path / "a.txt").write_text("1\n2\n")
    np.testing.assert_array_equal(resolve_anchors(mesh, tmp_path / "a.txt", face_model.landmarks), [1, 2])
    with pytest.raises(fd.FaceDriveError, match="also a marker"):
        resolve_anchors(mesh, face_model.landmarks[:1], face_model.landmarks)
    with pytest.raises(fd.FaceDriveError, match="expected 'auto'"):
        resolve_anchors(mesh, "everywhere", face_model.landmarks)
