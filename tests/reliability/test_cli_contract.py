"""Bad command-line input: exit 2, one line naming the argument or file, nothing written, inputs untouched."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import facedrive as fd
from facedrive.mesh import MESH_SUFFIXES

from tests.helpers import quad_grid
from tests.reliability.conftest import assert_refused, run_cli, snapshot


@pytest.fixture
def drive_case(tmp_path):
    mesh = quad_grid(7, 6)
    src = tmp_path / "source.obj"
    fd.save_mesh(src, mesh)
    markers = [0, 6, 20, 35, 41]
    mk = tmp_path / "markers.json"
    mk.write_text(json.dumps(markers))
    pos = tmp_path / "positions.csv"
    np.savetxt(pos, mesh.vertices[markers] + 0.1, delimiter=",")
    return {"dir": tmp_path, "src": src, "markers": mk, "pos": pos}


def _drive(case, out, *extra):
    return ["drive", case["src"], "--markers", case["markers"], "--positions", case["pos"], "-o", out, *extra]


def test_drive_output_that_is_an_existing_folder(drive_case, capsys):
    folder = drive_case["dir"] / "out.obj"
    folder.mkdir()
    before = snapshot(drive_case["dir"])
    code, _, err = run_cli(capsys, *_drive(drive_case, folder))
    assert_refused(code, err, "-o", folder)
    assert snapshot(drive_case["dir"]) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into any folder")
def test_drive_into_an_unwritable_folder(drive_case, capsys):
    locked = drive_case["dir"] / "locked"
    locked.mkdir(mode=0o555)
    code, _, err = run_cli(capsys, *_drive(drive_case, locked / "out.obj"))
    assert_refused(code, err, "-o", "not writable")
    assert list(locked.iterdir()) == []


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc, a folder nobody can create files in")
def test_drive_into_a_folder_the_system_refuses(drive_case, capsys):
    before = snapshot(drive_case["dir"])
    code, _, err = run_cli(capsys, *_drive(drive_case, "/proc/facedrive-out.obj"))
    assert_refused(code, err, "/proc")
    assert snapshot(drive_case["dir"]) == before


def test_positions_that_is_a_folder(drive_case, capsys):
    folder = drive_case["dir"] / "positions"
    folder.mkdir()
    out = drive_case["dir"] / "out.obj"
    code, _, err = run_cli(capsys, "drive", drive_case["src"], "--markers", drive_case["markers"],
                           "--positions", folder, "-o", out)
    assert_refused(code, err, "--positions", "directory")
    assert not out.exists()


def test_drive_help_offers_exactly_the_writable_formats(capsys):
    with pytest.raises(SystemExit):
        run_cli(capsys, "drive", "--help")
    text = " ".join(capsys.readouterr().out.split())
    assert ".off" not in text
    for suffix in MESH_SUFFIXES:
        assert suffix in text


def test_animate_output_folder_that_is_a_file(animate_case, capsys):
    plain = animate_case["dir"] / "frames"
    plain.write_text("not a folder")
    before = snapshot(animate_case["dir"])
    code, _, err = run_cli(capsys, "animate", *animate_case["common"], "-o", plain)
    assert_refused(code, err, "-o", plain)
    assert snapshot(animate_case["dir"]) == before


def test_animate_glb_output_that_is_a_folder(animate_case, capsys):
    folder = animate_case["dir"] / "take.glb"
    folder.mkdir()
    before = snapshot(animate_case["dir"])
    code, _, err = run_cli(capsys, "animate", *animate_case["common"], "-o", folder)
    assert_refused(code, err, "-o", folder)
    assert snapshot(animate_case["dir"]) == before


def test_preview_errors_name_preview(animate_case, capsys):
    out = animate_case["dir"] / "take.glb"
    preview = animate_case["dir"] / "p.jpg"
    code, _, err = run_cli(capsys, "animate", *animate_case["common"], "-o", out, "--preview", preview)
    assert_refused(code, err, "--preview", preview)
    assert "-o " not in err
    assert not out.exists() and not preview.exists()


@pytest.mark.parametrize("rate", ["1e300", "1e-300"])
def test_absurd_frame_rate_is_refused(animate_case, capsys, rate):
    take = animate_case["dir"] / "take.npy"
    np.save(take, animate_case["positions"])
    out = animate_case["dir"] / "take.glb"
    common = [animate_case["mesh_path"], take, *animate_case["common"][2:]]
    code, _, err = run_cli(capsys, "animate", *common, "--units", "mm", "--frame-rate", rate, "-o", out)
    assert_refused(code, err, "frame rate")
    assert not out.exists()


def _take_with_a_lost_marker(case, column: int):
    positions = case["positions"].copy()
    positions[:, column] = np.nan  # never seen
    take = case["dir"] / "holes.npz"
    np.savez(take, positions=positions, marker_names=np.array(case["names"]), frame_rate=30.0, units="mm")
    return take


def test_driving_marker_missing_for_the_whole_take_is_named(animate_case, capsys):
    take = _take_with_a_lost_marker(animate_case, 2)  # marker "c"
    out = animate_case["dir"] / "take.glb"
    code, _, err = run_cli(capsys, "animate", animate_case["mesh_path"], take, *animate_case["common"][2:], "-o", out)
    assert code == 0, err
    warning = [line for line in err.splitlines() if "'c'" in line]
    assert warning and str(take) in warning[0] and "every frame" in warning[0]


def test_stable_marker_missing_for_the_whole_take_is_refused_by_name(animate_case, capsys):
    take = _take_with_a_lost_marker(animate_case, 0)  # marker "a"
    out = animate_case["dir"] / "take.glb"
    code, _, err = run_cli(capsys, "animate", animate_case["mesh_path"], take, "--map", animate_case["map"],
                           "--stable-markers", "a,b,d,e", "--no-align", "--scaling", "off", "-o", out)
    assert_refused(code, err, "'a'", take, "--stable-markers")
    assert not out.exists()


def test_demo_negative_seed_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "demo"
    code, _, err = run_cli(capsys, "demo", "-o", out, "--seed", "-1")
    assert_refused(code, err, "--seed")
    assert not out.exists()


def test_good_animate_writes_a_folder_of_frames_that_read_back(animate_case, capsys):
    out = animate_case["dir"] / "frames"
    code, _, err = run_cli(capsys, "animate", *animate_case["common"], "-o", out)
    assert code == 0, err
    files = sorted(out.iterdir())
    assert len(files) == 12
    assert all(np.isfinite(fd.load_mesh(f).vertices).all() for f in files)
    assert [p.name for p in animate_case["dir"].iterdir() if p.name.startswith(".")] == []
