"""Reading and writing takes: round trips, conventions and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.motion import Take, read_take, write_c3d, write_csv, write_take, write_trc


def _take(n_frames=12, n_markers=4, units="mm", rate=120.0, up_axis="y", seed=0):
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-300.0, 300.0, size=(n_frames, n_markers, 3))
    positions[2, 1] = np.nan
    positions[5:9, 3] = np.nan
    positions[0, 0] = np.nan
    names = [f"marker_{j}" for j in range(n_markers)]
    return Take(positions, names, rate, units, up_axis, source="test")


def _assert_same(back: Take, take: Take, atol: float) -> None:
    assert back.marker_names == take.marker_names
    assert back.frame_rate == pytest.approx(take.frame_rate, rel=1e-9)
    assert back.units == take.units
    np.testing.assert_array_equal(np.isnan(back.positions), np.isnan(take.positions))
    np.testing.assert_allclose(back.positions, take.positions, atol=atol, equal_nan=True)


@pytest.mark.parametrize("units,rate,up_axis", [("mm", 120.0, "y"), ("m", 59.94, "z"), ("cm", 30.0, "y")])
def test_c3d_round_trip_keeps_nan_units_rate_and_up_axis(tmp_path, units, rate, up_axis):
    take = _take(units=units, rate=rate, up_axis=up_axis)
    write_c3d(tmp_path / "take.c3d", take)
    back = read_take(tmp_path / "take.c3d")
    # C3D stores float32
    _assert_same(back, take, atol=1e-4 * 300)
    assert back.up_axis == up_axis


def test_c3d_round_trip_past_255_markers(tmp_path):
    take = _take(n_frames=3, n_markers=300)
    write_c3d(tmp_path / "many.c3d", take)
    back = read_take(tmp_path / "many.c3d")
    assert back.marker_names == take.marker_names  # POINT:LABELS + LABELS2
    _assert_same(back, take, atol=0.03)


def test_a_relative_c3d_path_is_read_from_the_current_folder(tmp_path, monkeypatch):
    # the sandboxed parser is one child kept between files: a relative path is the caller's, not the child's
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        write_c3d(tmp_path / name / "take.c3d", _take(seed=ord(name)))
    for name in ("a", "b"):
        monkeypatch.chdir(tmp_path / name)
        _assert_same(read_take("take.c3d"), _take(seed=ord(name)), atol=0.03)


def test_c3d_with_other_suffix_case_is_written_in_place(tmp_path):
    take = _take()
    write_c3d(tmp_path / "TAKE.C3D", take)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["TAKE.C3D"]
    _assert_same(read_take(tmp_path / "TAKE.C3D"), take, atol=0.03)


@pytest.mark.parametrize("keep_bytes", [-1000, 1500, 600, 100])
def test_truncated_c3d_is_a_facedrive_error(tmp_path, keep_bytes):
    take = _take(n_frames=200, n_markers=5)
    write_c3d(tmp_path / "full.c3d", take)
    data = (tmp_path / "full.c3d").read_bytes()
    cut = data[:keep_bytes] if keep_bytes > 0 else data[:keep_bytes]
    (tmp_path / "cut.c3d").write_bytes(cut)
    with pytest.raises(FaceDriveError, match="cut.c3d"):
        read_take(tmp_path / "cut.c3d")


def test_garbage_c3d_is_a_facedrive_error(tmp_path):
    (tmp_path / "junk.c3d").write_bytes(b"this is not a c3d file at all" * 40)
    with pytest.raises(FaceDriveError, match="junk.c3d"):
        read_take(tmp_path / "junk.c3d")


@pytest.mark.parametrize("units", ["mm", "cm", "m"])
def test_trc_round_trip(tmp_path, units):
    take = _take(units=units, rate=100.0)
    write_trc(tmp_path / "take.trc", take)
    back = read_take(tmp_path / "take.trc")
    _assert_same(back, take, atol=1e-6)


def test_trc_in_opensim_layout_with_trailing_missing_cells(tmp_path):
    text = (
        "PathFileType\t4\t(X/Y/Z)\tface.trc\n"
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
        "60.00\t60.00\t3\t2\tmm\t60.00\t1\t3\n"
        "Frame#\tTime\tnose\t\t\tchin\t\t\n"
        "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
        "\n"
        "1\t0.000\t1.0\t2.0\t3.0\t4.0\t5.0\t6.0\n"
        "2\t0.017\t1.5\t2.5\t3.5\n"
        "3\t0.033\t\t\t\t4.5\t5.5\t6.5\n"
    )
    (tmp_path / "face.trc").write_text(text)
    take = read_take(tmp_path / "face.trc")
    assert take.marker_names == ["nose", "chin"] and take.frame_rate == 60.0 and take.units == "mm"
    expected = np.array([[[1, 2, 3], [4, 5, 6]], [[1.5, 2.5, 3.5], [np.nan] * 3],
                         [[np.nan] * 3, [4.5, 5.5, 6.5]]])
    np.testing.assert_array_equal(take.positions, expected)


def test_trc_without_rate_takes_it_from_the_time_column(tmp_path):
    take = _take(rate=50.0)
    write_trc(tmp_path / "take.trc", take)
    lines = (tmp_path / "take.trc").read_text().splitlines()
    lines[2] = "\t".join(["", ""] + lines[2].split("\t")[2:])  # blank DataRate and CameraRate
    (tmp_path / "norate.trc").write_text("\n".join(lines) + "\n")
    assert read_take(tmp_path / "norate.trc").frame_rate == 50.0


def test_trc_truncated_and_unknown_units_are_errors(tmp_path):
    take = _take()
    write_trc(tmp_path / "take.trc", take)
    lines = (tmp_path / "take.trc").read_text().splitlines()
    (tmp_path / "short.trc").write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(FaceDriveError, match="NumFrames"):
        read_take(tmp_path / "short.trc")
    lines[2] = lines[2].replace("\tmm\t", "\tinch\t")
    (tmp_path / "inch.trc").write_text("\n".join(lines) + "\n")
    with pytest.raises(FaceDriveError, match="unknown length unit 'inch'"):
        read_take(tmp_path / "inch.trc")
    # the option declares the unit and overrides the file
    assert read_take(tmp_path / "inch.trc", units="cm").units == "cm"


@pytest.mark.parametrize("layout", ["wide", "long"])
def test_csv_round_trip(tmp_path, layout):
    take = _take(rate=240.0)
    write_csv(tmp_path / "take.csv", take, layout=layout)
    back = read_take(tmp_path / "take.csv", units="mm")
    _assert_same(back, take, atol=1e-6)


def test_csv_wide_colon_style_and_frame_gaps(tmp_path):
    (tmp_path / "w.csv").write_text(
        "Frame,Time,nose:X,nose:Y,nose:Z,chin:X,chin:Y,chin:Z\n"
        "10,0.1,1,2,3,4,5,6\n"
        "12,0.12,1,2,3,,,\n"
    )
    take = read_take(tmp_path / "w.csv", units="cm")
    assert take.marker_names == ["nose", "chin"] and take.frame_rate == 100.0
    assert take.n_frames == 3  # frame 11 is absent: every marker missing there
    assert np.isnan(take.positions[1]).all() and np.isnan(take.positions[2, 1]).all()


def test_csv_errors(tmp_path):
    (tmp_path / "a.csv").write_text("frame,nose_x,nose_y\n0,1,2\n")
    with pytest.raises(FaceDriveError, match="marker 'nose' has no z column"):
        read_take(tmp_path / "a.csv", units="mm", frame_rate=30)
    (tmp_path / "b.csv").write_text("frame,nose_x,nose_y,nose_z\n0,1,2,3\n1,1,2\n")
    with pytest.raises(FaceDriveError, match="inconsistent columns: row 3"):
        read_take(tmp_path / "b.csv", units="mm", frame_rate=30)
    (tmp_path / "c.csv").write_text("frame,nose_x,nose_y,nose_z\n0,1,2,3\n1,1,2,3\n")
    with pytest.raises(FaceDriveError, match="frame rate"):
        read_take(tmp_path / "c.csv", units="mm")
    with pytest.raises(FaceDriveError, match="length unit"):
        read_take(tmp_path / "c.csv", frame_rate=30)
    assert read_take(tmp_path / "c.csv", units="mm", frame_rate=30).n_frames == 2
    (tmp_path / "d.csv").write_text("frame,nose_x,nose_y,nose_z,comment\n0,1,2,3,hi\n")
    with pytest.raises(FaceDriveError, match="'comment' is neither"):
        read_take(tmp_path / "d.csv", units="mm", frame_rate=30)
    (tmp_path / "e.csv").write_text("frame,marker,x,y,z\n0,nose,1,2,3\n0,nose,1,2,3\n")
    with pytest.raises(FaceDriveError, match="appears twice in frame 0"):
        read_take(tmp_path / "e.csv", units="mm", frame_rate=30)
    (tmp_path / "f.csv").write_text("frame,nose_x,nose_y,nose_z\n0,1,oops,3\n")
    with pytest.raises(FaceDriveError, match="non-numeric value 'oops'"):
        read_take(tmp_path / "f.csv", units="mm", frame_rate=30)
    (tmp_path / "g.csv").write_text("frame,nose_x,nose_y,nose_z\n")
    with pytest.raises(FaceDriveError, match="empty take"):
        read_take(tmp_path / "g.csv", units="mm", frame_rate=30)
    (tmp_path / "h.csv").write_text("frame,time,nose_x,nose_y,nose_z\n0,0,1,2,3\n1,0.1,1,2,3\n2,0.5,1,2,3\n")
    with pytest.raises(FaceDriveError, match="not uniformly sampled"):
        read_take(tmp_path / "h.csv", units="mm")


def test_npy_and_npz(tmp_path):
    take = _take()
    np.save(tmp_path / "p.npy", take.positions)
    with pytest.raises(FaceDriveError, match="frame rate"):
        read_take(tmp_path / "p.npy", units="mm")
    back = read_take(tmp_path / "p.npy", units="mm", frame_rate=120.0)
    np.testing.assert_array_equal(back.positions, take.positions)
    assert back.marker_names[0] == "M000"
    write_take(tmp_path / "t.npz", take)
    _assert_same(read_take(tmp_path / "t.npz"), take, atol=0.0)
    np.savez(tmp_path / "bad.npz", pos=take.positions)
    with pytest.raises(FaceDriveError, match="no 'positions'"):
        read_take(tmp_path / "bad.npz")


def test_bad_paths_and_suffixes(tmp_path):
    with pytest.raises(FaceDriveError, match="no such file"):
        read_take(tmp_path / "absent.c3d")
    (tmp_path / "x.bvh").write_text("HIERARCHY")
    with pytest.raises(FaceDriveError, match="unknown take format"):
        read_take(tmp_path / "x.bvh")
    (tmp_path / "empty.trc").write_text("")
    with pytest.raises(FaceDriveError, match="empty"):
        read_take(tmp_path / "empty.trc")
    with pytest.raises(FaceDriveError, match="does not exist"):
        write_trc(tmp_path / "no" / "dir.trc", _take())
    with pytest.raises(FaceDriveError, match="cannot write"):
        write_take(tmp_path / "t.bvh", _take())


def test_take_validation():
    with pytest.raises(FaceDriveError, match="empty take"):
        Take(np.zeros((0, 3, 3)), ["a", "b", "c"], 30.0)
    with pytest.raises(FaceDriveError, match="every marker is missing"):
        Take(np.full((2, 1, 3), np.nan), ["a"], 30.0)
    with pytest.raises(FaceDriveError, match="appears twice"):
        Take(np.zeros((1, 2, 3)), ["a", "a"], 30.0)
    with pytest.raises(FaceDriveError, match="frame rate must be positive"):
        Take(np.zeros((1, 1, 3)), ["a"], 0.0)
    with pytest.raises(FaceDriveError, match="unknown length unit"):
        Take(np.zeros((1, 1, 3)), ["a"], 30.0, units="furlong")
    with pytest.raises(FaceDriveError, match="infinite"):
        Take(np.full((1, 1, 3), np.inf), ["a"], 30.0)
    partial = np.zeros((1, 2, 3))
    partial[0, 1, 2] = np.nan
    assert Take(partial, ["a", "b"], 30.0).present.tolist() == [[True, False]]


def test_unit_and_up_axis_conversion():
    take = _take(units="mm", up_axis="z")
    np.testing.assert_allclose(take.to_units("m").positions, take.positions / 1000.0, equal_nan=True)
    assert take.to_units("cm").to_units("mm").positions == pytest.approx(take.positions, nan_ok=True)
    up = Take(np.array([[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]), ["up", "right", "fwd"], 30.0,
              up_axis="z")
    y_up = up.to_up_axis("y")
    # up stays up, right stays right, and forward (away from the viewer) becomes -z: right-handed
    np.testing.assert_allclose(y_up.positions[0], [[0, 1, 0], [1, 0, 0], [0, 0, -1]], atol=1e-15)
    # the images of the basis vectors e_x, e_y, e_z form a proper rotation (det +1, not a mirror)
    basis = Take(np.eye(3)[None], ["ex", "ey", "ez"], 30.0, up_axis="z").to_up_axis("y").positions[0].T
    np.testing.assert_allclose(basis @ basis.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(basis) == pytest.approx(1.0)
    np.testing.assert_allclose(y_up.to_up_axis("z").positions, up.positions, atol=1e-15)
    assert y_up.up_axis == "y"


def test_csv_long_names_with_commas_survive(tmp_path):
    take = Take(np.arange(6.0).reshape(1, 2, 3), ["lip, upper", "chin"], 30.0)
    write_csv(tmp_path / "q.csv", take, layout="long")
    back = read_take(tmp_path / "q.csv", units="mm", frame_rate=30.0)
    assert back.marker_names == ["lip, upper", "chin"]
    assert json.dumps(back.positions.tolist()) == json.dumps(take.positions.tolist())
