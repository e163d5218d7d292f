"""Inputs that are valid numbers but would give NaN-free wrong answers: refused by name instead.

Classes: coordinates so large that squared and fourth-power terms lose every digit; systems
that are singular or ill-conditioned yet solve without an error (k-harmonic weights, RBF
interpolation); marker positions given as complex numbers; CSV time columns from which no
rate follows; markers missing from every neutral frame, named by name.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import facedrive as fd
from facedrive.mesh import MAX_COORDINATE
from facedrive.motion import Take, read_take, write_trc

from tests.reliability.conftest import MARKER_VERTICES, run_cli


@pytest.mark.parametrize("scale", [1e16, 1e50, 1e300])
def test_a_mesh_beyond_the_coordinate_limit_is_refused_by_every_baseline(tmp_path, animate_case, scale):
    huge = tmp_path / "huge.obj"
    mesh = animate_case["mesh"]
    huge.write_text(fd.mesh.obj_text(mesh.vertices * scale, mesh.faces))
    assert scale > MAX_COORDINATE
    loaded = fd.load_mesh(huge)  # reading is exact at any finite scale
    np.testing.assert_array_equal(loaded.vertices, mesh.vertices * scale)
    markers = list(MARKER_VERTICES.values())
    for method in ("laplacian", "biharmonic", "arap", "rbf", "rbf-tps"):
        with pytest.raises(fd.FaceDriveError, match=f"^{method}: {huge}: a vertex coordinate .* rescale the mesh"):
            fd.make_driver(method, loaded, markers)
    if scale <= 1e100:  # SSLPA normalises its mesh: the same answer at any scale float64 holds
        target = mesh.vertices[markers] + 0.05
        reference = fd.make_driver("sslpa-ltsa", mesh, markers).drive(target)
        scaled = fd.make_driver("sslpa-ltsa", loaded, markers).drive(target * scale) / scale
        np.testing.assert_allclose(scaled, reference, atol=1e-9)


def _six_vertices(lift: float) -> tuple[fd.Mesh, list[int]]:
    # five markers, four on a plane and one lifted off it by ``lift``: the affine term of an
    # RBF needs them off one plane, and a tiny lift passes a rank test yet conditions badly
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, lift], [0.5, 0.5, 0], [2, 2, 0]], float)
    faces = np.array([[0, 1, 2], [1, 3, 2], [2, 3, 4], [3, 5, 4], [1, 5, 3]])
    return fd.Mesh(vertices, faces), [0, 1, 2, 3, 5]


@pytest.mark.parametrize("method", ["rbf", "rbf-tps"])
@pytest.mark.parametrize("lift", [1e-3, 1e-8, 1e-11, 1e-13, 1e-15])
def test_rbf_refuses_an_ill_conditioned_system_or_stays_bounded(method, lift):
    mesh, markers = _six_vertices(lift)
    motion = np.random.default_rng(0).normal(scale=0.01, size=(len(markers), 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no raw LinAlgWarning either
        try:
            driver = fd.make_driver(method, mesh, markers)
        except fd.FaceDriveError as refused:
            assert str(refused).startswith(f"{method}: ") and "ill-conditioned" in str(refused) or "plane" in str(
                refused)
            return
        moved = driver.drive(mesh.vertices[markers] + motion) - mesh.vertices
    assert np.abs(moved).max() <= 1e4 * np.abs(motion).max()


def test_a_singular_k_harmonic_system_is_named_by_the_driver_that_asked():
    line = fd.Mesh(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], float), np.array([[0, 1, 2], [1, 2, 3]]))
    for method in ("arap", "biharmonic"):
        with pytest.raises(fd.FaceDriveError, match=rf"^{method}: the 2-harmonic system is singular"):
            fd.make_driver(method, line, [0, 3])


def test_fuzzed_small_meshes_drive_finitely_or_are_refused():
    # random small meshes, degenerate ones included: a driver either refuses by name or returns
    # finite vertices that reproduce the markers (harmonic weights: exactly)
    rng = np.random.default_rng(1234)
    for _ in range(40):
        n = int(rng.integers(4, 9))
        vertices = rng.normal(size=(n, 3)) * rng.choice([1.0, 1e-6], size=(n, 1))
        vertices[:, 2] *= rng.choice([1.0, 0.0])  # some meshes flat
        faces = np.array([rng.choice(n, 3, replace=False) for _ in range(int(rng.integers(2, 2 * n)))])
        markers = sorted(rng.choice(n, int(rng.integers(2, n)), replace=False).tolist())
        for method in ("biharmonic", "arap"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # igl's own prints are not under test here
                try:
                    driver = fd.make_driver(method, fd.Mesh(vertices, faces), markers)
                    target = vertices[markers] + 0.01
                    out = driver.drive(target)
                except fd.FaceDriveError as refused:
                    assert str(refused).startswith(f"{method}: ")
                    continue
            assert np.isfinite(out).all()
            np.testing.assert_allclose(out[markers], target, atol=1e-6)


def test_csv_times_that_give_no_rate_are_refused_without_a_raw_warning(tmp_path):
    cases = {"equal": "0,0.5\n1,0.5\n", "huge": "0,0\n1,1e308\n"}
    for name, rows in cases.items():
        path = tmp_path / f"{name}.csv"
        path.write_text("frame,time,a_x,a_y,a_z\n" + "".join(f"{row},1,2,3\n" for row in rows.splitlines()))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(fd.FaceDriveError, match="time column") as info:
                read_take(path, units="mm")
        assert str(info.value).startswith(str(path))


def test_a_marker_missing_from_every_neutral_frame_is_named_by_name(tmp_path, capsys, animate_case):
    positions = animate_case["positions"].copy()
    lost = animate_case["names"][2]
    positions[:, 2] = np.nan
    take = tmp_path / "lost.trc"
    write_trc(take, Take(positions, animate_case["names"], frame_rate=30.0, units="mm"))
    code, _, err = run_cli(capsys, "animate", animate_case["mesh_path"], take, "--map", animate_case["map"],
                           "--neutral-frames", "0:5", "-o", tmp_path / "out.npz")
    # the warning that the marker is never seen comes first; the refusal is the last line
    assert code == 2 and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("facedrive: error: ") and str(take) in last and "no neutral frames" in last
    assert "--map" in last
    assert f"markers {lost} " in last and "marker 2" not in err
    assert json.loads(animate_case["map"].read_text())[lost] == MARKER_VERTICES[lost]


def test_a_failed_igl_factorisation_is_a_refusal_naming_the_driver(monkeypatch, animate_case):
    # igl raises a bare RuntimeError when it cannot factor; below the coordinate limit's guard
    # (lifted here) a 1e100 mesh is such a case for both of ARAP's systems
    monkeypatch.setattr(fd.mesh, "MAX_COORDINATE", float("inf"))
    mesh = animate_case["mesh"]
    huge = fd.Mesh(mesh.vertices * 1e100, mesh.faces)
    for initial in ("biharmonic", "source"):
        with pytest.raises(fd.FaceDriveError, match=r"^arap: the .* (singular|cannot be factored)"):
            fd.make_driver("arap", huge, list(MARKER_VERTICES.values()), initial=initial)


_CELLS = ["", "0", "1", "-1", "0.5", "1e-320", "1e200", "1e300", "1e400", "-1e400", "nan", "inf", "2000000000",
          "9223372036854775807", "-9223372036854775809", "1.5", "abc", "1e16"]


@given(layout=st.sampled_from(["wide", "long"]),
       rows=st.lists(st.lists(st.sampled_from(_CELLS), min_size=5, max_size=5), min_size=1, max_size=6))
@settings(max_examples=150, derandomize=True, deadline=None)
def test_fuzzed_csv_takes_read_or_are_refused_without_a_raw_warning(tmp_path_factory, layout, rows):
    header = "frame,time,a_x,a_y,a_z" if layout == "wide" else "frame,time,x,y,z,marker"
    body = "".join(",".join(row) + ("" if layout == "wide" else ",a") + "\n" for row in rows)
    path = tmp_path_factory.mktemp("csv") / "take.csv"
    path.write_text(header + "\n" + body)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            take = read_take(path, units="mm", frame_rate=30.0)
        except fd.FaceDriveError as refused:
            assert str(refused).startswith(str(path)) and "\n" not in str(refused)
            return
    assert np.isfinite(take.positions[take.present]).all()
