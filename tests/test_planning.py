"""fd.plan_markers: the rank-one greedy against brute force with real drivers, and its contract."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive import planning
from facedrive.planning import plan_markers, planning_error, smooth_random_fields, training_fields

from tests.helpers import quad_grid, tri_grid


def _smooth_training(mesh, count=6, seed=0):
    """Smooth displacement fields of a small grid: low-frequency sines with random phases."""
    rng = np.random.default_rng(seed)
    v = mesh.vertices
    out = np.zeros((count, len(v), 3))
    for t in range(count):
        k = rng.uniform(0.5, 2.0, size=(3, 2))
        phase = rng.uniform(0, np.pi, size=3)
        out[t] = 0.1 * np.sin(np.pi * (v[:, :2] @ k.T) + phase)
    return out


def _brute_force_greedy(driver, mesh, fields, start, steps, **params):
    chosen = list(start)
    for _ in range(steps):
        best, best_err = None, np.inf
        for j in range(mesh.n_vertices):
            if j in chosen:
                continue
            markers = np.array(chosen + [j])
            err = planning_error(fd.make_driver(driver, mesh, markers, **params), mesh, markers, fields)
            if err < best_err:
                best, best_err = j, err
        chosen.append(best)
    return chosen


@pytest.mark.parametrize("refactor_every", [2, 40])
def test_greedy_picks_what_brute_force_with_the_real_driver_picks(monkeypatch, refactor_every):
    """The rank-one gains (and the Woodbury term between factorisations) are the driver's exact error changes."""
    monkeypatch.setattr(planning, "_SHORTLIST", 10_000)  # evaluate every candidate exactly
    monkeypatch.setattr(planning, "_REFACTOR_EVERY", refactor_every)
    monkeypatch.setattr(planning, "_SWAP_PASSES", 0)  # the greedy pass alone
    mesh = quad_grid(7, 6)
    training = _smooth_training(mesh)
    keep = np.array([0, 41])
    fields = training_fields(training, mesh.n_vertices)
    plan = plan_markers(mesh, 6, training=training, keep=keep)
    expected = _brute_force_greedy("sslpa-ltsa", mesh, fields, keep.tolist(), 4, unlabelled="keep")
    assert plan.tolist() == expected


def test_biharmonic_fast_path_matches_brute_force(monkeypatch):
    monkeypatch.setattr(planning, "_SHORTLIST", 10_000)
    monkeypatch.setattr(planning, "_SWAP_PASSES", 0)
    mesh = tri_grid(7, 6)
    training = _smooth_training(mesh, seed=1)
    fields = training_fields(training, mesh.n_vertices)
    keep = np.array([3, 38])
    plan = plan_markers(mesh, 5, training=training, keep=keep, driver="biharmonic")
    assert plan.tolist() == _brute_force_greedy("biharmonic", mesh, fields, keep.tolist(), 3)


def test_plan_is_distinct_keeps_and_excludes_and_is_deterministic(sparse_face_model):
    mesh = sparse_face_model.mesh()
    training = sparse_face_model.expressions[:8]
    keep = np.array([5, 90, 200, 333, 601])
    exclude = np.setdiff1d(np.arange(0, mesh.n_vertices, 3), keep)
    plan = plan_markers(mesh, 25, training=training, keep=keep, exclude=exclude)
    assert len(plan) == 25 and len(np.unique(plan)) == 25
    assert plan[:5].tolist() == keep.tolist()
    assert not np.isin(plan[5:], exclude).any()
    assert np.array_equal(plan, plan_markers(mesh, 25, training=training, keep=keep, exclude=exclude))


def test_planned_layout_beats_random_on_its_training_shapes(sparse_face_model):
    # the paper's sparse face: the real face's shapes at 620 vertices (the full face took 90 s for the same property)
    mesh = sparse_face_model.mesh()
    training = sparse_face_model.expressions[:12].astype(np.float64)
    fields = training_fields(training, mesh.n_vertices)
    plan = plan_markers(mesh, 40, training=training)
    planned = planning_error(fd.FaceDriver(mesh, plan), mesh, plan, fields)
    randoms = []
    for seed in range(3):
        markers = np.random.default_rng(seed).choice(mesh.n_vertices, 40, replace=False)
        randoms.append(planning_error(fd.FaceDriver(mesh, markers), mesh, markers, fields))
    assert planned < 0.8 * min(randoms)


def test_geometry_only_plan_is_seeded():
    mesh = quad_grid(9, 8)
    a = plan_markers(mesh, 8, seed=3)
    assert np.array_equal(a, plan_markers(mesh, 8, seed=3))
    assert len(np.unique(a)) == 8
    fields = smooth_random_fields(mesh, 8, seed=3, n_fields=5)
    assert fields.shape == (72, 5)
    assert np.allclose(fields.mean(axis=0), 0) and np.allclose(np.sqrt(np.mean(fields**2, axis=0)), 1)


def test_training_fields_carry_the_training_error():
    """The PCA columns give the same summed driven error as the raw shapes (the planner's objective)."""
    mesh = quad_grid(7, 6)
    training = _smooth_training(mesh, count=4)
    markers = np.array([0, 6, 20, 35, 41])
    drv = fd.FaceDriver(mesh, markers)
    fields = training_fields(training, mesh.n_vertices)
    driven = drv.drive(mesh.vertices[markers] + training[:, markers]) - mesh.vertices
    raw = np.sum((driven - training) ** 2)
    via_fields = planning_error(drv, mesh, markers, fields) ** 2 * mesh.n_vertices * fields.shape[1]
    assert np.isclose(raw, via_fields, rtol=1e-6)


def test_generic_driver_path_returns_a_plan():
    mesh = tri_grid(7, 6)
    plan = plan_markers(mesh, 6, training=_smooth_training(mesh), driver="rbf")
    assert len(np.unique(plan)) == 6


@pytest.mark.parametrize("kwargs, message", [
    (dict(count=True), "count must be an integer"),
    (dict(count=2.0), "count must be an integer"),
    (dict(count=5, keep=[1, 2], exclude=[2]), "also in exclude"),
    (dict(count=1, keep=[1, 2]), "fewer than the 2 vertices to keep"),
    (dict(count=50, exclude=list(range(20))), "only 22 vertices"),
    (dict(count=5, driver="pca"), "driver must be one of"),
    (dict(count=5, keep=[99]), "keep: index 99"),
    (dict(count=5, training=np.zeros((3, 4, 3))), "training: expected displacements of shape"),
    (dict(count=5, seed=-1), "seed must be an integer >= 0"),
])
def test_bad_arguments_are_one_line_errors(kwargs, message):
    mesh = quad_grid(7, 6)
    count = kwargs.pop("count")
    with pytest.raises(fd.FaceDriveError, match=message):
        plan_markers(mesh, count, **kwargs)


def test_exchange_passes_reach_a_swap_optimum_of_the_real_driver(monkeypatch):
    """After the exchange passes no single swap lowers the real driver's error, and the error never rose."""
    monkeypatch.setattr(planning, "_SHORTLIST", 10_000)
    mesh = quad_grid(7, 6)
    training = _smooth_training(mesh, seed=2)
    fields = training_fields(training, mesh.n_vertices)
    Q, beta = planning._system("sslpa-ltsa", mesh, {})
    allowed = np.ones(mesh.n_vertices, bool)
    allowed[[0, 41]] = False
    keep = np.array([0, 41])
    greedy = planning._greedy(Q, beta, fields, keep, allowed, 6)
    swapped = planning._greedy(Q, beta, fields, keep, allowed, 6, swap_passes=10)
    assert swapped[:2].tolist() == [0, 41] and len(np.unique(swapped)) == 6

    def error(markers):
        markers = np.asarray(markers)
        return planning_error(fd.FaceDriver(mesh, markers, unlabelled="keep"), mesh, markers, fields)

    best = error(swapped)
    assert best <= error(greedy) + 1e-12
    for j in swapped[2:]:
        for i in np.setdiff1d(np.arange(mesh.n_vertices), swapped):
            assert error(np.where(swapped == j, i, swapped)) >= best - 1e-9
