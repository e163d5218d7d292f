"""FaceDriver: invariants of eq. 16-20, the factor and operator paths, batches and missing markers."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd

from tests.helpers import quad_grid

CONFIGS = [("lle", 2), ("ltsa", 1), ("ltsa", 2), ("ltsa", 3)]


def _markers(n, m=14, seed=3):
    return np.random.default_rng(seed).choice(n, size=m, replace=False)


def _affine(x, seed=0):
    rng = np.random.default_rng(seed)
    A = np.eye(3) + 0.3 * rng.standard_normal((3, 3))
    return x @ A.T + rng.standard_normal(3)


@pytest.mark.parametrize("method,dim", CONFIGS)
@pytest.mark.parametrize("beta", [10.0, np.inf])
def test_labels_equal_to_source_reproduce_the_source(grid, method, dim, beta):
    mk = _markers(grid.n_vertices)
    drv = fd.FaceDriver(grid, mk, method=method, dim=dim, beta=beta, formulation="displacement")
    np.testing.assert_allclose(drv.drive(grid.vertices[mk]), grid.vertices, atol=1e-10)


@pytest.mark.parametrize("formulation", ["absolute", "displacement"])
def test_absolute_ltsa3_reproduces_the_source_too(grid, formulation):
    mk = _markers(grid.n_vertices)
    drv = fd.FaceDriver(grid, mk, method="ltsa", dim=3, formulation=formulation)
    np.testing.assert_allclose(drv.drive(grid.vertices[mk]), grid.vertices, atol=1e-9)


def test_absolute_lle_does_not_reproduce_the_source(grid):
    # eq. 16 in absolute coordinates pulls free vertices toward L's null space (method.md)
    mk = _markers(grid.n_vertices)
    drv = fd.FaceDriver(grid, mk, method="lle", formulation="absolute")
    assert fd.rms(drv.drive(grid.vertices[mk]), grid.vertices) > 1e-4


@pytest.mark.parametrize("formulation", ["absolute", "displacement"])
@pytest.mark.parametrize("beta", [10.0, np.inf])
def test_affine_map_is_reproduced_exactly_by_ltsa3(grid, formulation, beta):
    mk = _markers(grid.n_vertices)
    target = _affine(grid.vertices)
    drv = fd.FaceDriver(grid, mk, method="ltsa", dim=3, beta=beta, formulation=formulation)
    np.testing.assert_allclose(drv.drive(target[mk]), target, atol=1e-8)


@pytest.mark.parametrize("method,dim", CONFIGS)
@pytest.mark.parametrize("formulation", ["absolute", "displacement"])
def test_translating_labels_translates_the_result(grid, method, dim, formulation):
    mk = _markers(grid.n_vertices)
    rng = np.random.default_rng(5)
    y = grid.vertices[mk] + 0.05 * rng.standard_normal((len(mk), 3))
    shift = np.array([0.3, -1.2, 2.5])
    drv = fd.FaceDriver(grid, mk, method=method, dim=dim, formulation=formulation)
    np.testing.assert_allclose(drv.drive(y + shift), drv.drive(y) + shift, atol=1e-9)


@pytest.mark.parametrize("method,dim", CONFIGS)
def test_hard_constraints_hit_the_labels(grid, method, dim):
    mk = _markers(grid.n_vertices)
    y = _affine(grid.vertices)[mk] + 0.01
    X = fd.FaceDriver(grid, mk, method=method, dim=dim, beta=np.inf).drive(y)
    np.testing.assert_allclose(X[mk], y, atol=1e-12)


def test_soft_labels_approach_hard_as_beta_grows(grid):
    mk = _markers(grid.n_vertices)
    y = _affine(grid.vertices)[mk] + 0.02 * np.random.default_rng(0).standard_normal((len(mk), 3))
    hard = fd.FaceDriver(grid, mk, beta=np.inf).drive(y)
    gaps = [np.abs(fd.FaceDriver(grid, mk, beta=b).drive(y) - hard).max() for b in (1.0, 100.0, 1e4)]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-3


def test_solution_satisfies_the_normal_equations(grid):
    # (L + beta S) X = beta S Y   (eq. 19-20)
    mk = _markers(grid.n_vertices)
    y = _affine(grid.vertices)[mk]
    drv = fd.FaceDriver(grid, mk, method="lle", beta=10.0, formulation="absolute")
    X = drv.drive(y)
    S = np.zeros(grid.n_vertices)
    S[mk] = 1.0
    rhs = np.zeros_like(X)
    rhs[mk] = 10.0 * y
    np.testing.assert_allclose(drv.L @ X + 10.0 * S[:, None] * X, rhs, atol=1e-9)


@pytest.mark.parametrize("beta", [10.0, np.inf])
@pytest.mark.parametrize("formulation", ["absolute", "displacement"])
def test_operator_and_factor_paths_agree_and_batches_match_frames(grid, beta, formulation):
    mk = _markers(grid.n_vertices)
    rng = np.random.default_rng(2)
    frames = grid.vertices[mk][None] + 0.05 * rng.standard_normal((5, len(mk), 3))
    with_op = fd.FaceDriver(grid, mk, beta=beta, formulation=formulation, operator=True)
    without = fd.FaceDriver(grid, mk, beta=beta, formulation=formulation, operator=False)
    assert with_op.has_operator and not without.has_operator
    batch = with_op.drive(frames)
    assert batch.shape == (5, grid.n_vertices, 3)
    np.testing.assert_allclose(batch, without.drive(frames), atol=1e-10)
    for f in range(5):
        np.testing.assert_allclose(batch[f], without.drive(frames[f]), atol=1e-10)


def test_float32_operator_is_close(grid):
    mk = _markers(grid.n_vertices)
    y = _affine(grid.vertices)[mk]
    x64 = fd.FaceDriver(grid, mk).drive(y)
    x32 = fd.FaceDriver(grid, mk, dtype="float32").drive(y)
    assert np.abs(x32 - x64).max() < 1e-5


@pytest.mark.parametrize("beta", [10.0, np.inf])
@pytest.mark.parametrize("operator", [True, False])
@pytest.mark.parametrize("formulation", ["absolute", "displacement"])
def test_missing_markers_equal_a_driver_without_them(grid, beta, operator, formulation):
    mk = _markers(grid.n_vertices, m=16)
    rng = np.random.default_rng(4)
    frames = grid.vertices[mk][None] + 0.05 * rng.standard_normal((6, len(mk), 3))
    gone = np.zeros((6, len(mk)), dtype=bool)
    gone[1, [2, 5]] = True
    gone[2, [2, 5]] = True  # a repeated pattern, served from the cache
    gone[4, [0, 7, 8, 15]] = True
    holed = frames.copy()
    holed[gone] = np.nan
    drv = fd.FaceDriver(grid, mk, beta=beta, operator=operator, formulation=formulation)
    result = drv.drive(holed, missing="solve")
    for f in range(6):
        keep = ~gone[f]
        ref = fd.FaceDriver(grid, mk[keep], beta=beta, formulation=formulation).drive(frames[f][keep])
        np.testing.assert_allclose(result[f], ref, atol=1e-8)


def test_missing_markers_are_refused_unless_asked(grid):
    mk = _markers(grid.n_vertices)
    y = grid.vertices[mk].copy()
    y[3] = np.nan
    drv = fd.FaceDriver(grid, mk)
    with pytest.raises(fd.FaceDriveError, match="non-finite value for marker 3"):
        drv.drive(y)
    y[:] = np.nan
    with pytest.raises(fd.FaceDriveError, match="every marker is missing"):
        drv.drive(y[None], missing="solve")


def test_component_without_markers_is_refused_or_kept():
    a, b = quad_grid(5, 5), quad_grid(4, 4, seed=1)
    verts = np.concatenate([a.vertices, b.vertices + 3.0])
    faces = np.concatenate([a.faces, b.faces + a.n_vertices])
    mesh = fd.Mesh(verts, faces)
    mk = np.array([0, 4, 12, 20, 24])  # all on the first grid
    with pytest.raises(fd.FaceDriveError, match=r"component 1 \(16 vertices"):
        fd.FaceDriver(mesh, mk)
    drv = fd.FaceDriver(mesh, mk, unlabelled="keep")
    X = drv.drive(verts[mk] + 1.0)
    np.testing.assert_allclose(X[25:], verts[25:])  # the unlabelled grid is left unchanged
    np.testing.assert_allclose(X[:25], verts[:25] + 1.0, atol=1e-9)


@pytest.mark.parametrize("solver", fd.factor.available_solvers())
def test_operator_rows_by_inverse_rows_match_solves_with_anchors_and_a_kept_component(solver):
    # vertex markers take Factor.inverse_rows (markers and anchors ordered last); an unlabelled component makes
    # the system smaller than the mesh, so the rows are scattered into the active columns
    a, b = quad_grid(6, 6), quad_grid(4, 4, seed=1)
    mesh = fd.Mesh(np.concatenate([a.vertices, b.vertices + 3.0]), np.concatenate([a.faces, b.faces + a.n_vertices]))
    mk, anchors = np.array([0, 5, 14, 21, 30, 35]), np.array([2, 33])
    y = mesh.vertices[mk] + np.random.default_rng(0).normal(scale=0.1, size=(len(mk), 3))
    for dtype, atol in (("float64", 1e-11), ("float32", 1e-5)):
        kwargs = dict(anchors=anchors, unlabelled="keep", solver=solver, dtype=dtype)
        fast = fd.FaceDriver(mesh, mk, operator=True, **kwargs)
        slow = fd.FaceDriver(mesh, mk, operator=False, **kwargs)
        np.testing.assert_allclose(fast.drive(y), slow.drive(y), atol=atol)
        K, base = fast.affine_operator()
        np.testing.assert_allclose(K[36:], 0.0)  # the kept component does not follow the markers
    if solver == "cholmod":
        assert fast.ordering == "amd+last"


def test_isolated_vertex_is_left_alone_without_nan():
    grid = quad_grid(4, 4)
    verts = np.concatenate([grid.vertices, [[9.0, 9.0, 9.0]]])
    mesh = fd.Mesh(verts, grid.faces)
    drv = fd.FaceDriver(mesh, [0, 3, 12, 15, 5], unlabelled="keep")
    X = drv.drive(verts[[0, 3, 12, 15, 5]] * 1.1)
    assert np.isfinite(X).all() and np.allclose(X[-1], verts[-1])


def test_accepts_vertices_with_faces_and_explicit_patches(grid):
    mk = _markers(grid.n_vertices)
    P = [np.asarray(p) for p in fd.make_patches(grid, kind="one-ring")]
    a = fd.FaceDriver(grid.vertices, mk, faces=grid.faces, patches=P)
    b = fd.FaceDriver(grid, mk, patches="one-ring")
    y = _affine(grid.vertices)[mk]
    np.testing.assert_allclose(a.drive(y), b.drive(y), atol=1e-12)


@pytest.mark.parametrize("solver", ["cholespy", "scipy"])
def test_solver_backends_agree(grid, solver):
    mk = _markers(grid.n_vertices)
    y = _affine(grid.vertices)[mk]
    ref = fd.FaceDriver(grid, mk, operator=False).drive(y)
    np.testing.assert_allclose(fd.FaceDriver(grid, mk, operator=False, solver=solver).drive(y), ref, atol=1e-10)


def test_bad_arguments(grid):
    n = grid.n_vertices
    with pytest.raises(fd.FaceDriveError, match="outside"):
        fd.FaceDriver(grid, [0, n])
    with pytest.raises(fd.FaceDriveError, match="more than once"):
        fd.FaceDriver(grid, [0, 1, 1])
    with pytest.raises(fd.FaceDriveError, match="beta"):
        fd.FaceDriver(grid, [0, 1], beta=0)
    with pytest.raises(fd.FaceDriveError, match="formulation"):
        fd.FaceDriver(grid, [0, 1], formulation="relative")
    with pytest.raises(fd.FaceDriveError, match="4 non-coplanar"):
        fd.FaceDriver(grid, [0, 1, 2], method="ltsa", dim=3)
    drv = fd.FaceDriver(grid, [0, 1, 2, 30])
    with pytest.raises(fd.FaceDriveError, match=r"expected shape \(4, 3\)"):
        drv.drive(np.zeros((3, 3)))


def test_rms_is_the_papers_measure():
    X = np.zeros((4, 3))
    T = np.zeros((4, 3))
    T[0] = [3.0, 4.0, 0.0]
    assert fd.rms(X, T) == pytest.approx(np.sqrt(25 / 4))


def test_drives_the_bundled_face_better_than_doing_nothing(face_model):
    from facedrive.datasets import sample_pair

    pair = sample_pair(face_model, seed=0, preset="jaw-open")
    mk = np.unique(np.concatenate([face_model.landmarks, np.arange(0, 11248, 97)]))
    X = fd.FaceDriver(face_model.mesh(pair.source), mk).drive(pair.target[mk])
    assert fd.rms(X, pair.target) < 0.2 * fd.rms(pair.source, pair.target)


def test_singular_configuration_is_a_clear_error():
    # one-ring patches of a quad grid have 5 vertices: LTSA with d=3 leaves too much free
    mesh = quad_grid(9, 9)
    mk = _markers(mesh.n_vertices, m=20)
    with pytest.raises(fd.FaceDriveError, match="not positive definite"):
        fd.FaceDriver(mesh, mk, method="ltsa", dim=3, patches="one-ring")


@pytest.mark.parametrize("beta", [10.0, np.inf])
@pytest.mark.parametrize("formulation", ["absolute", "displacement"])
def test_anchors_are_labels_held_at_the_source(grid, beta, formulation):
    mk = np.array([0, 7, 20, 33, 41, 48])
    anchors = np.array([5, 6, 12, 13])
    y = _affine(grid.vertices)[mk]
    drv = fd.FaceDriver(grid, mk, anchors=anchors, beta=beta, formulation=formulation)
    labels = np.concatenate([mk, anchors])
    ref = fd.FaceDriver(grid, labels, beta=beta, formulation=formulation).drive(
        np.concatenate([y, grid.vertices[anchors]]))
    np.testing.assert_allclose(drv.drive(y), ref, atol=1e-10)
    frames = np.stack([y, y + 0.1])
    frames[1, 2] = np.nan
    got = drv.drive(frames, missing="solve")[1]
    keep = np.ones(len(mk), dtype=bool)
    keep[2] = False
    ref2 = fd.FaceDriver(grid, np.concatenate([mk[keep], anchors]), beta=beta, formulation=formulation).drive(
        np.concatenate([frames[1][keep], grid.vertices[anchors]]))
    np.testing.assert_allclose(got, ref2, atol=1e-8)
    with pytest.raises(fd.FaceDriveError, match="also a marker"):
        fd.FaceDriver(grid, mk, anchors=[0, 5])


@pytest.mark.parametrize("operator", [True, False])
def test_affine_operator_reproduces_drive(grid, operator):
    mk = _markers(grid.n_vertices)
    anchors = np.setdiff1d(np.arange(grid.n_vertices), mk)[:3]
    drv = fd.FaceDriver(grid, mk, anchors=anchors, operator=operator)
    K, b = drv.affine_operator()
    y = _affine(grid.vertices)[mk]
    assert K.shape == (grid.n_vertices, len(mk)) and b.shape == (grid.n_vertices, 3)
    np.testing.assert_allclose(K @ y + b, drv.drive(y), atol=1e-10)


@pytest.mark.parametrize("operator", [True, False])
def test_drive_writes_into_a_preallocated_batch(grid, operator):
    mk = _markers(grid.n_vertices)
    frames = grid.vertices[mk][None] + 0.05 * np.random.default_rng(9).standard_normal((4, len(mk), 3))
    drv = fd.FaceDriver(grid, mk, operator=operator)
    block = np.empty((4, 3, grid.n_vertices))
    view = block.transpose(0, 2, 1)
    returned = drv.drive(frames, out=view)
    np.testing.assert_allclose(view, drv.drive(frames), atol=1e-12)
    assert np.shares_memory(returned, block)
    plain = np.empty((4, grid.n_vertices, 3))
    drv.drive(frames, out=plain)  # any other layout is filled by a copy
    np.testing.assert_allclose(plain, view, atol=1e-12)
    with pytest.raises(fd.FaceDriveError, match="out"):
        drv.drive(frames, out=np.empty((3, grid.n_vertices, 3)))


# ---------------------------------------------------------------- bad input, scale, singular systems (issue 12)


@pytest.mark.parametrize("positions, message", [
    ("abc", "string"),
    ([["a", "b", "c"]] * 14, "numeric"),
    (np.ones((14, 3)) * (1 + 1j), "complex"),
    ([[0.0, 0.0, 0.0], [1.0, 2.0]], "rectangular"),
])
def test_drive_refuses_what_is_not_real_numbers(grid, positions, message):
    drv = fd.FaceDriver(grid, _markers(grid.n_vertices))
    with pytest.raises(fd.FaceDriveError, match=message):
        drv.drive(positions)


def test_rms_of_nothing_is_an_error():
    with pytest.raises(fd.FaceDriveError, match="no vertices"):
        fd.rms(np.zeros((0, 3)), np.zeros((0, 3)))


@pytest.mark.parametrize("reg", [np.inf, np.nan, -1.0])
def test_lle_regulariser_must_be_a_positive_finite_number(grid, reg):
    with pytest.raises(fd.FaceDriveError, match="reg"):
        fd.FaceDriver(grid, _markers(grid.n_vertices), method="lle", reg=reg)


@pytest.mark.parametrize("kwargs, message", [
    (dict(k=True, patches="k-ring"), "k must be an integer"),
    (dict(k=2.0, patches="k-ring"), "k must be an integer"),
    (dict(dim=True), "dim must be an integer"),
    (dict(dim=2.0), "dim must be an integer"),
    (dict(dim=4), "dim must be one of"),
    (dict(method="pca"), "method must be one of"),
    (dict(formulation="relative"), "formulation must be one of"),
    (dict(unlabelled="drop"), "unlabelled must be one of"),
    (dict(patches="knn"), "patches must be one of"),
    (dict(solver="umfpack"), "solver must be one of"),
    (dict(dtype="float16"), "dtype must be one of"),
    (dict(beta=0), "beta must be positive"),
    (dict(beta=np.nan), "beta must be positive"),
    (dict(beta="ten"), "beta must be a number"),
])
def test_arguments_are_validated_with_the_common_vocabulary(grid, kwargs, message):
    with pytest.raises(fd.FaceDriveError, match=message):
        fd.FaceDriver(grid, _markers(grid.n_vertices), **kwargs)


@pytest.mark.parametrize("scale", [1e-200, 1e-80, 1e-12, 1.0, 1e12, 1e50, 1e100])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_results_do_not_depend_on_the_units(grid, scale, dtype):
    mk = _markers(grid.n_vertices)
    rng = np.random.default_rng(2)
    y = grid.vertices[mk] + 0.05 * rng.standard_normal((len(mk), 3))
    reference = fd.FaceDriver(grid, mk).drive(y)
    if dtype == "float32" and not 1e-30 <= scale <= 1e30:
        with pytest.raises(fd.FaceDriveError, match="float32 cannot hold"):
            fd.FaceDriver(fd.Mesh(grid.vertices * scale, grid.faces), mk, dtype=dtype)
        return
    scaled = fd.FaceDriver(fd.Mesh(grid.vertices * scale, grid.faces), mk, dtype=dtype).drive(y * scale)
    assert np.isfinite(scaled).all()
    tolerance = 1e-9 if dtype == "float64" else 1e-5
    np.testing.assert_allclose(scaled / scale, reference, atol=tolerance * np.ptp(grid.vertices))


def test_extents_float64_cannot_hold_are_refused(grid):
    with pytest.raises(fd.FaceDriveError, match="extent"):
        fd.FaceDriver(fd.Mesh((2 * grid.vertices - 1) * 1.5e308, grid.faces), _markers(grid.n_vertices))
    with pytest.raises(fd.FaceDriveError, match="extent"):
        fd.FaceDriver(fd.Mesh(grid.vertices * 1e-300, grid.faces), _markers(grid.n_vertices))


def test_a_result_that_overflows_is_an_error_not_inf(grid):
    mk = np.flatnonzero(grid.vertices[:, 0] < 0.5)[::3]
    huge = fd.Mesh(grid.vertices * 1e308, grid.faces)
    drv = fd.FaceDriver(huge, mk)
    with pytest.raises(fd.FaceDriveError, match="not finite"):
        drv.drive(huge.vertices[mk] + np.array([1.2e308, 0, 0]))  # finite input, far side lands beyond 1.8e308


@pytest.mark.parametrize("method,dim", CONFIGS)
@pytest.mark.parametrize("beta", [10.0, np.inf])
def test_one_quad_with_one_marker_is_refused_or_exact(method, dim, beta):
    quad = fd.Mesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.]]), np.array([[0, 1, 2, 3]]))
    try:
        drv = fd.FaceDriver(quad, [0], method=method, dim=dim, beta=beta)
    except fd.FaceDriveError as exc:
        assert "not positive definite" in str(exc) or "non-coplanar" in str(exc)
        return
    shift = np.array([[0.5, -0.25, 2.0]])
    np.testing.assert_allclose(drv.drive(quad.vertices[[0]] + shift), quad.vertices + shift, atol=1e-8)


def test_one_quad_with_one_marker_and_ltsa_dim2_is_singular():
    # LTSA d=2 on one planar quad: every in-plane affine map is free, one marker pins only translation
    quad = fd.Mesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.]]), np.array([[0, 1, 2, 3]]))
    with pytest.raises(fd.FaceDriveError, match="not positive definite"):
        fd.FaceDriver(quad, [0], method="ltsa", dim=2, beta=np.inf)


def test_repr_names_the_factor_backend(grid):
    from facedrive.factor import available_solvers

    assert f"solver={available_solvers()[0]!r}" in repr(fd.FaceDriver(grid, _markers(grid.n_vertices)))
    assert "solver='scipy'" in repr(fd.FaceDriver(grid, _markers(grid.n_vertices), solver="scipy"))


def test_operator_in_blocks_matches_solves_and_float32_is_close(grid, monkeypatch):
    import facedrive.solve as solve

    monkeypatch.setattr(solve, "_OPERATOR_BLOCK_COLUMNS", 3)  # several column blocks
    mk = _markers(grid.n_vertices)
    y = grid.vertices[mk] + 0.05
    by_solves = fd.FaceDriver(grid, mk, operator=False).drive(y)
    np.testing.assert_allclose(fd.FaceDriver(grid, mk, operator=True).drive(y), by_solves, atol=1e-12)
    single = fd.FaceDriver(grid, mk, operator=True, dtype="float32").drive(y)
    np.testing.assert_allclose(single, by_solves, atol=1e-5)


def test_patches_module_and_deprecated_function():
    import importlib

    module = importlib.import_module("facedrive.patches")
    assert fd.patches is module and callable(fd.make_patches)
    quad = fd.Mesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.]]), np.array([[0, 1, 2, 3]]))
    with pytest.warns(DeprecationWarning, match="make_patches"):
        old = fd.patches(quad)
    np.testing.assert_array_equal(old.indices, fd.make_patches(quad).indices)


def test_public_choice_tuples_and_defaults_drive_the_cli():
    import facedrive.solve as solve
    from facedrive.cli import build_parser

    from facedrive.drivers import driver_names

    parsers = {name: p for g in build_parser()._subparsers._group_actions for name, p in g.choices.items()}
    actions = {a.dest: a for a in parsers["drive"]._actions
               if a.dest in ("method", "patches", "formulation", "beta", "k", "dim", "solver")}
    # every command drives with any registry name (the bare patch models meaning SSLPA), default first
    for command in ("drive", "animate"):
        method = next(a for a in parsers[command]._actions if a.dest == "method")
        assert tuple(method.choices) == tuple(driver_names()) and method.default == driver_names()[0]
    assert tuple(actions["patches"].choices) == solve.PATCH_KINDS
    assert tuple(actions["formulation"].choices) == solve.FORMULATIONS
    assert tuple(actions["solver"].choices) == solve.SOLVERS
    assert actions["beta"].default == solve.DEFAULT_BETA and actions["k"].default == solve.DEFAULT_K
    assert actions["dim"].default == solve.DEFAULT_DIM


# ---------------------------------------------------------------------------- issue 10: travel and budget


def test_a_driver_with_its_operator_pickles_and_drives_the_same(face_model):
    import pickle

    markers = np.concatenate([face_model.landmarks, np.arange(5, 11248, 97)])
    driver = fd.FaceDriver(face_model.mesh(), np.unique(markers), dtype="float32")
    y = face_model.neutral[driver.markers] + 0.2
    y[3] = np.nan  # the missing-marker path needs no factor either
    copy = pickle.loads(pickle.dumps(driver))
    assert copy._system.factor is None and driver._system.factor is None  # let go once the operator exists
    np.testing.assert_array_equal(copy.drive(y[None], missing="solve"), driver.drive(y[None], missing="solve"))
    without = fd.FaceDriver(face_model.mesh(), np.unique(markers), operator=False)
    with pytest.raises(TypeError, match="cannot be pickled"):
        pickle.dumps(without)


def test_an_operator_over_the_budget_is_skipped_with_a_message(face_model):
    markers = face_model.landmarks
    n = face_model.n_vertices
    operator_only = n * (len(markers) + 3) * 4
    with pytest.warns(RuntimeWarning, match="exceeds memory_budget"):
        # the budget covers the operator alone, not the float64 columns its build holds: honest counting refuses it
        driver = fd.FaceDriver(face_model.mesh(), markers, dtype="float32", memory_budget=operator_only * 1.01)
    assert not driver.has_operator and "triangular solves" in driver.operator_note
    assert fd.FaceDriver(face_model.mesh(), markers, dtype="float32").has_operator  # the default admits it


# ---------------------------------------------------------------------------- issue 16: grouped parameters


def test_grouped_parameters_build_the_driver_the_flat_keywords_build(face_model):
    from facedrive.solve import Formulation, PatchModel, SolveOptions

    mesh, markers = face_model.mesh(), face_model.landmarks
    grouped = fd.FaceDriver(mesh, markers, patch_model=PatchModel(method="lle"), formulation=Formulation(beta=5.0),
                            solve_options=SolveOptions(dtype="float32"))
    flat = fd.FaceDriver(mesh, markers, method="lle", beta=5.0, dtype="float32")
    y = face_model.neutral[markers] + 0.05
    np.testing.assert_array_equal(grouped.drive(y), flat.drive(y))
    assert (grouped.method, grouped.beta, grouped.dtype.name) == ("lle", 5.0, "float32")
    assert fd.FaceDriver(mesh, markers, formulation="absolute").formulation == "absolute"
    with pytest.raises(fd.FaceDriveError, match="beta: given both"):
        fd.FaceDriver(mesh, markers, formulation=Formulation(), beta=3.0)
    with pytest.raises(TypeError, match="unexpected keyword argument 'colour'"):
        fd.FaceDriver(mesh, markers, colour="red")
    with pytest.raises(fd.FaceDriveError, match="dim must be one of"):
        PatchModel(dim=4)
@pytest.mark.parametrize("beta", [10.0, np.inf])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_a_batch_with_many_missing_patterns_equals_its_frames_alone(grid, beta, dtype):
    # patterns of several sizes, some shared by several frames (served by one inverse), anchors as extra labels
    mk = _markers(grid.n_vertices, m=16)
    anchors = np.setdiff1d(np.arange(0, grid.n_vertices, 9), mk)[:3]
    rng = np.random.default_rng(8)
    frames = grid.vertices[mk][None] + 0.05 * rng.standard_normal((30, len(mk), 3))
    gone = rng.random((30, len(mk))) < rng.uniform(0.0, 0.4, (30, 1))
    gone[10:15] = gone[3]
    gone[:, 0] = False  # no frame loses every marker
    holed = frames.copy()
    holed[gone] = np.nan
    drv = fd.FaceDriver(grid, mk, beta=beta, anchors=anchors, dtype=dtype)
    batch = drv.drive(holed, missing="solve")
    alone = np.stack([drv.drive(h, missing="solve") for h in holed])
    np.testing.assert_allclose(batch, alone, atol=1e-12 if dtype == "float64" else 1e-6)
    for f in (3, 12, 20):
        keep = ~gone[f]
        ref = fd.FaceDriver(grid, mk[keep], beta=beta, anchors=anchors).drive(frames[f][keep])
        np.testing.assert_allclose(batch[f], ref, atol=1e-8 if dtype == "float64" else 1e-5)


def test_missing_patterns_past_the_gain_limit_are_refused_by_frame(grid, monkeypatch):
    # the bound on the gains clears patterns cheaply; past it the exact gains decide, and name the frame
    import facedrive.solve as solve

    mk = _markers(grid.n_vertices, m=16)
    drv = fd.FaceDriver(grid, mk)
    y = np.repeat(grid.vertices[mk][None], 4, axis=0)
    y[2, [1, 4]] = np.nan
    y[3, 5] = np.nan
    assert np.isfinite(drv.drive(y, missing="solve")).all()
    monkeypatch.setattr(solve, "_GAIN_LIMIT", 1e-6)  # every real gain is past it
    with pytest.raises(fd.FaceDriveError, match="frame 2 misses 2 markers.*cannot be solved"):
        drv.drive(y[:3], missing="solve")
    with pytest.raises(fd.FaceDriveError, match="frame 1 misses 1 markers"):
        drv.drive(y[[0, 3]], missing="solve")


def test_a_float32_product_that_overflows_is_an_error_not_inf(grid):
    mk = np.flatnonzero(grid.vertices[:, 0] < 0.5)[::3]
    big = fd.Mesh(grid.vertices * 1e30, grid.faces)  # the largest extent float32 accepts
    drv = fd.FaceDriver(big, mk, dtype="float32")
    assert np.isfinite(drv.drive(big.vertices[mk])).all()
    with pytest.raises(fd.FaceDriveError, match="not finite"):
        drv.drive(big.vertices[mk] + np.array([3e38, 0, 0]))  # float32 inputs, a float32 product beyond 3.4e38
