"""The refinement of a marker map by the take's motion (facedrive.refine)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import facedrive as fd
from facedrive.animate import TakePreparation
from facedrive.errors import FaceDriveError
from facedrive.evaluate import leave_one_out
from facedrive.motion import SurfacePoint, Take
from facedrive.motion.markers import MarkerBinding
from facedrive.refine import MapRefinement, refine_map
from facedrive.surface_points import SurfacePoints

# the take's markers are already on the mesh, in its frame: no stabilisation, no rescaling, no rotation
_PREPARED = TakePreparation(stabilise=False, retarget="none", align=False, anchors="none", neutral_frames="0:1")


def _sheet(n=13):
    """A gently curved quad sheet, (n x n) vertices, 1 unit across."""
    u, v = np.meshgrid(np.linspace(-0.5, 0.5, n), np.linspace(-0.5, 0.5, n), indexing="ij")
    vertices = np.stack([u.ravel(), v.ravel(), 0.3 * (u**2 + v**2).ravel()], axis=1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    return fd.Mesh(vertices, np.stack([a, a + n, a + n + 1, a + 1], axis=1))


def _affine_take(mesh, points, seed=0, frames=24):
    """The true points under a random small affine motion per frame (frame 0 at rest)."""
    rng = np.random.default_rng(seed)
    motions = np.eye(3) + 0.15 * rng.standard_normal((frames, 3, 3))
    motions[0] = np.eye(3)
    shifts = 0.05 * rng.standard_normal((frames, 3))
    shifts[0] = 0
    return np.einsum("fij,mj->fmi", motions, points) + shifts[:, None]


def _interior_triangles(mesh, count, seed):
    """Random fan triangles away from the sheet's edge and random barycentric weights on them."""
    rng = np.random.default_rng(seed)
    centre = mesh.vertices[mesh.triangles()].mean(axis=1)
    inner = np.flatnonzero(np.abs(centre[:, :2]).max(axis=1) < 0.3)
    return inner[rng.choice(len(inner), count, replace=False)], rng.dirichlet(np.ones(3) * 3, size=count)


def test_refinement_moves_displaced_points_back_to_where_the_motion_says():
    mesh = _sheet()
    triangles, weights = _interior_triangles(mesh, 16, seed=1)
    truth = SurfacePoints.on_triangles(mesh, triangles, weights)
    names = [f"m{i}" for i in range(len(truth))]
    true_positions = truth.positions(mesh)
    take = Take(_affine_take(mesh, true_positions), names, 30.0, units="cm", up_axis="y")
    # the "geometric" map: every point moved within its triangle (its weights rolled)
    wrong = SurfacePoints.on_triangles(mesh, triangles, np.roll(weights, 1, axis=1))
    mapping = MarkerBinding(names, wrong, mesh).as_mapping()
    start = np.linalg.norm(wrong.positions(mesh) - true_positions, axis=1)
    assert start.mean() > 0.01  # the displaced map is visibly off (edge 1/12)

    refined = refine_map(mesh, take, mapping, preparation=_PREPARED, radius=0.1, rounds=4)
    assert isinstance(refined, MapRefinement)
    after = np.linalg.norm(refined.points - true_positions, axis=1)
    # affine motion is what SSLPA-LTSA reproduces (LOO 7e-4 at the true points): they explain every marker
    assert after.mean() < 0.7 * start.mean()
    assert refined.rms_after < 0.5 * refined.rms_before
    assert (refined.moved <= refined.radius + 1e-12).all()
    assert all(isinstance(v, SurfacePoint) for v in refined.mapping.values())
    # the reported errors are the leave-one-out of the map it returns
    cv = leave_one_out(mesh, take, refined.mapping, frame_step=1, preparation=_PREPARED)
    np.testing.assert_allclose(cv.errors, refined.loo_after, rtol=1e-6, atol=1e-9)
    report = json.loads(json.dumps(refined.as_json(), allow_nan=False))
    assert set(report["markers"]) == set(names) and report["loo_rms_after"] < report["loo_rms_before"]
    assert "moved" in refined.report("cm").splitlines()[0]


def test_a_map_that_the_motion_explains_stays_put_and_vertex_maps_stay_vertices():
    mesh = _sheet()
    rng = np.random.default_rng(3)
    i, j = np.meshgrid(np.arange(1, 12, 3), np.arange(1, 12, 3), indexing="ij")  # every third vertex inside
    vertices = rng.choice((i * 13 + j).ravel(), 14, replace=False)
    names = [f"v{i}" for i in range(len(vertices))]
    take = Take(_affine_take(mesh, mesh.vertices[vertices], seed=4), names, 30.0, units="cm", up_axis="y")
    mapping = dict(zip(names, vertices.tolist(), strict=True))
    refined = refine_map(mesh, take, mapping, preparation=_PREPARED, radius=0.2)
    assert refined.mapping == mapping and refined.rounds == 0 and not refined.moved.any()
    assert refined.rms_after == pytest.approx(refined.rms_before) and refined.rms_before < 2e-3  # sheet 1 across

    # each displaced to a neighbouring vertex in a random direction (a shift of them all alike would be
    # invisible: the motion says where markers are relative to one another): back to the true vertex
    step = rng.choice([-13, -1, 1, 13], size=len(vertices))  # the sheet's grid is 13 vertices wide
    moved = {n: int(v + s) for (n, v), s in zip(mapping.items(), step, strict=True)}
    refined = refine_map(mesh, take, moved, preparation=_PREPARED, radius=0.1)
    assert all(isinstance(v, int) for v in refined.mapping.values())
    back = sum(refined.mapping[n] == mapping[n] for n in names)
    assert back >= 10 and refined.rms_after < 0.6 * refined.rms_before, (back, refined.history)


def test_refusals():
    mesh = _sheet()
    names = ["a", "b", "c", "d", "e"]
    vertices = [40, 50, 60, 70, 80]
    take = Take(_affine_take(mesh, mesh.vertices[vertices]), names, 30.0, units="cm", up_axis="y")
    mapping = dict(zip(names, vertices, strict=True))
    with pytest.raises(FaceDriveError, match="SSLPA"):
        refine_map(mesh, take, mapping, method="rbf", preparation=_PREPARED)
    with pytest.raises(FaceDriveError, match="penalty"):
        refine_map(mesh, take, mapping, penalty=-1, preparation=_PREPARED)
    with pytest.raises(FaceDriveError, match="blocks"):
        refine_map(mesh, take, mapping, blocks=1, preparation=_PREPARED)
    with pytest.raises(FaceDriveError, match="allowed"):
        refine_map(mesh, take, mapping, allowed=np.zeros(3, bool), preparation=_PREPARED)
    with pytest.raises(FaceDriveError, match="at least 4"):
        refine_map(mesh, take, dict(list(mapping.items())[:3]), preparation=_PREPARED)
