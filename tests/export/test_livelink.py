"""Live Link Face CSV: the published column list, ARKit name mapping, timecodes, and the curves equal the rig fit."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.export.livelink import (LIVE_LINK_FACE_COLUMNS, arkit_mapping, head_angles, head_rotations,
                                       livelink_timecodes, read_curves_map, write_livelink_csv)
from facedrive.export.rig import Rig, fit_rig

# The header of a CSV that Live Link Face exports, copied as published (for example by the Live Link Face CSV readers
# for Blender and Unity); written out here, not built from the module's tables, so the test checks the module.
PUBLISHED_HEADER = (
    "Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,EyeLookInLeft,EyeLookOutLeft,EyeLookUpLeft,EyeSquintLeft,"
    "EyeWideLeft,EyeBlinkRight,EyeLookDownRight,EyeLookInRight,EyeLookOutRight,EyeLookUpRight,EyeSquintRight,"
    "EyeWideRight,JawForward,JawRight,JawLeft,JawOpen,MouthClose,MouthFunnel,MouthPucker,MouthRight,MouthLeft,"
    "MouthSmileLeft,MouthSmileRight,MouthFrownLeft,MouthFrownRight,MouthDimpleLeft,MouthDimpleRight,MouthStretchLeft,"
    "MouthStretchRight,MouthRollLower,MouthRollUpper,MouthShrugLower,MouthShrugUpper,MouthPressLeft,MouthPressRight,"
    "MouthLowerDownLeft,MouthLowerDownRight,MouthUpperUpLeft,MouthUpperUpRight,BrowDownLeft,BrowDownRight,BrowInnerUp,"
    "BrowOuterUpLeft,BrowOuterUpRight,CheekPuff,CheekSquintLeft,CheekSquintRight,NoseSneerLeft,NoseSneerRight,"
    "TongueOut,HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll"
)


def _read(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    return rows[0], rows[1:]


def test_the_header_is_the_published_column_list(tmp_path):
    assert ",".join(LIVE_LINK_FACE_COLUMNS) == PUBLISHED_HEADER
    write_livelink_csv(tmp_path / "c.csv", np.zeros((2, 1)), ["jawOpen"], 30.0)
    header, rows = _read(tmp_path / "c.csv")
    assert ",".join(header) == PUBLISHED_HEADER
    assert all(row[1] == "61" and len(row) == len(header) for row in rows)  # 52 blendshapes + 9 head and eye values
    assert all(float(v) == 0.0 for row in rows for v in row[-9:])  # no head motion given, no eye rotation


def _rotation(yaw, pitch, roll):
    """R_y(yaw) R_x(pitch) R_z(roll), angles in radians, (F,) each."""
    c, s = np.cos, np.sin
    one, zero = np.ones_like(yaw), np.zeros_like(yaw)
    ry = np.stack([c(yaw), zero, s(yaw), zero, one, zero, -s(yaw), zero, c(yaw)], -1).reshape(-1, 3, 3)
    rx = np.stack([one, zero, zero, zero, c(pitch), -s(pitch), zero, s(pitch), c(pitch)], -1).reshape(-1, 3, 3)
    rz = np.stack([c(roll), -s(roll), zero, s(roll), c(roll), zero, zero, zero, one], -1).reshape(-1, 3, 3)
    return ry @ rx @ rz


def test_head_angles_reproduce_the_rotation_in_units_of_180_degrees(tmp_path):
    rng = np.random.default_rng(3)
    yaw, roll = rng.uniform(-np.pi, np.pi, (2, 40))
    pitch = rng.uniform(-0.49 * np.pi, 0.49 * np.pi, 40)
    rotations = _rotation(yaw, pitch, roll)
    angles = head_angles(rotations)
    np.testing.assert_allclose(angles, np.stack([yaw, pitch, roll], axis=1) / np.pi, atol=1e-12)
    np.testing.assert_allclose(_rotation(*(np.pi * angles.T)), rotations, atol=1e-12)
    # the nose (+z) of a positive yaw turns toward the face's left (+x), of a positive pitch down (-y)
    assert (_rotation(np.array([0.3]), np.zeros(1), np.zeros(1)) @ [0, 0, 1])[0, 0] > 0
    assert (_rotation(np.zeros(1), np.array([0.3]), np.zeros(1)) @ [0, 0, 1])[0, 1] < 0
    rotations[5] = np.nan  # a frame without a head pose
    write_livelink_csv(tmp_path / "h.csv", np.zeros((40, 1)), ["jawOpen"], 30.0, head=rotations)
    header, rows = _read(tmp_path / "h.csv")
    written = np.array([[float(v) for v in row[-9:]] for row in rows])
    np.testing.assert_allclose(written[:, :3], np.where(np.arange(40)[:, None] == 5, 0.0, angles), atol=1e-8)
    assert header[-9:-6] == ["HeadYaw", "HeadPitch", "HeadRoll"] and not written[:, 3:].any()  # eyes: 0
    with pytest.raises(FaceDriveError, match="rotations for"):
        write_livelink_csv(tmp_path / "bad.csv", np.zeros((3, 1)), ["jawOpen"], 30.0, head=rotations)


def test_ict_style_names_map_automatically(face_model):
    mapping = arkit_mapping(face_model.expression_names)
    assert mapping.unmapped == () and mapping.undriven == ("TongueOut",)
    names = face_model.expression_names
    assert mapping.sources["BrowDownLeft"] == (names.index("browDown_L"),)
    assert mapping.sources["EyeBlinkRight"] == (names.index("eyeBlink_R"),)
    assert mapping.sources["JawOpen"] == (names.index("jawOpen"),)
    assert mapping.sources["BrowInnerUp"] == (names.index("browInnerUp_L"), names.index("browInnerUp_R"))
    assert mapping.sources["CheekPuff"] == (names.index("cheekPuff_L"), names.index("cheekPuff_R"))
    other = arkit_mapping(["EyeBlinkLeft", "eyeBlink.R", "MOUTHCLOSE", "wrinkle"])
    assert set(other.sources) == {"EyeBlinkLeft", "EyeBlinkRight", "MouthClose"} and other.unmapped == ("wrinkle",)


def test_the_curves_equal_the_rig_fit_weights(tmp_path, face_model):
    mesh = face_model.mesh()
    names = face_model.expression_names
    rng = np.random.default_rng(3)
    true_weights = rng.uniform(0, 1, (15, len(names))) ** 2
    frames = mesh.vertices + np.tensordot(true_weights, face_model.expressions, axes=1)
    frames += rng.normal(0, 0.01, frames.shape)  # not exactly in the rig's span: the fit, not the truth, is written
    fit = fit_rig(Rig(names, face_model.expressions), mesh, frames)
    write_livelink_csv(tmp_path / "curves.csv", fit.weights, names, 60.0)
    header, rows = _read(tmp_path / "curves.csv")
    table = np.array([[float(v) for v in row[2:]] for row in rows])
    for column, arkit in enumerate(header[2:54]):
        expected = {"BrowInnerUp": ("browInnerUp_L", "browInnerUp_R"), "CheekPuff": ("cheekPuff_L", "cheekPuff_R"),
                    "TongueOut": ()}.get(arkit)
        if expected is None:  # one rig shape, ARKit-style: e.g. EyeBlinkLeft from eyeBlink_L
            stem, side = (arkit[:-4], "_L") if arkit.endswith("Left") else (arkit[:-5], "_R") if arkit.endswith(
                "Right") else (arkit, "")
            shape = [n for n in names if n.lower() == arkit.lower()] or [  # jawRight, mouthLeft: one shape
                n for n in names if n.lower() == (stem + side).lower()]
            assert len(shape) == 1, arkit
            expected = tuple(shape)
        want = fit.weights[:, [names.index(n) for n in expected]].mean(axis=1) if expected else 0.0
        np.testing.assert_allclose(table[:, column], want, atol=5e-9, err_msg=arkit)
    assert [row[0] for row in rows[:2]] == ["00:00:00:00.000", "00:00:00:01.000"]


def test_timecodes_count_frames_and_subframes():
    codes = livelink_timecodes(3601 * 30 + 1, 30.0)
    assert codes[30] == "00:00:01:00.000" and codes[-1] == "01:00:01:00.000"
    assert livelink_timecodes(1002, 59.94)[1001] == "00:00:16:41.000"  # 59.94: counted at 60, non-drop
    assert livelink_timecodes(3, 100 / 3)[1:] == ["00:00:00:01.020", "00:00:00:02.040"]  # exact time on a 34 fps code


def test_a_json_map_overrides_and_bad_maps_are_refused(tmp_path):
    path = tmp_path / "map.json"
    path.write_text(json.dumps({"smile_left": "MouthSmileLeft", "jawOpen": None}))
    mapping = arkit_mapping(["smile_left", "jawOpen", "mouthClose"], read_curves_map(path))
    assert mapping.sources == {"MouthClose": (2,), "MouthSmileLeft": (0,)} and mapping.unmapped == ("jawOpen",)
    path.write_text(json.dumps({"smile_left": "MouthSmileLeftt"}))
    with pytest.raises(FaceDriveError, match="'MouthSmileLeftt' .* is not one of ARKit's 52"):
        read_curves_map(path)
    path.write_text("[1, 2]")
    with pytest.raises(FaceDriveError, match="expected a JSON object"):
        read_curves_map(path)
    with pytest.raises(FaceDriveError, match="has no shape 'ghost'"):
        arkit_mapping(["jawOpen"], {"ghost": "JawOpen"})


def test_a_rig_whose_names_do_not_map_is_refused_by_name(tmp_path):
    with pytest.raises(FaceDriveError, match="no shape name maps to an ARKit blendshape .'shape_a', 'shape_b'"):
        write_livelink_csv(tmp_path / "c.csv", np.zeros((2, 2)), ["shape_a", "shape_b"], 30.0)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    from facedrive.sampledata import write_sample_data

    return write_sample_data(tmp_path_factory.mktemp("livelink") / "sample")


def _animate(sample, *extra):
    from facedrive.cli import main

    return main(["animate", str(sample["neutral.obj"]), str(sample["take.c3d"]), "--map",
                 str(sample["marker-map.json"]), "--anchors", str(sample["anchors.txt"]), "--neutral-frames", "0:30",
                 "--quiet", *extra])


def test_cli_livelink_curves_equal_the_rig_weights_csv(sample, tmp_path, capsys):
    rig = str(sample["rig.npz"])
    assert _animate(sample, "--rig", rig, "-o", str(tmp_path / "weights.csv")) == 0
    assert _animate(sample, "--rig", rig, "-o", str(tmp_path / "curves.csv"), "--curves", "livelink") == 0
    assert "TongueOut" in capsys.readouterr().err  # the curve no rig shape drives is named
    weights_header, weight_rows = _read(tmp_path / "weights.csv")
    header, rows = _read(tmp_path / "curves.csv")
    assert ",".join(header) == PUBLISHED_HEADER and len(rows) == len(weight_rows)
    weights = np.array([[float(v) for v in row[2:]] for row in weight_rows])
    curves = np.array([[float(v) for v in row[2:54]] for row in rows])
    shapes = weights_header[2:]
    np.testing.assert_allclose(curves[:, header.index("JawOpen") - 2], weights[:, shapes.index("jawOpen")], atol=1e-6)
    np.testing.assert_allclose(curves[:, header.index("BrowInnerUp") - 2],
                               weights[:, [shapes.index("browInnerUp_L"), shapes.index("browInnerUp_R")]].mean(axis=1),
                               atol=1e-6)
    # the stabilised take's head motion is in the head columns: the same rotations as the stabilisation's
    from facedrive.animate import animate_take
    from facedrive.mesh import load_mesh
    from facedrive.motion import read_take

    mapping = {k: int(v) for k, v in json.loads(sample["marker-map.json"].read_text()).items()}
    result = animate_take(load_mesh(sample["neutral.obj"]), read_take(sample["take.c3d"]), mapping,
                          anchors=np.loadtxt(sample["anchors.txt"], dtype=np.int64), neutral_frames=slice(0, 30))
    expected = head_rotations(result)
    head = np.array([[float(v) for v in row[-9:-6]] for row in rows])
    posed = np.isfinite(expected).all(axis=(1, 2))
    assert posed.all() and np.abs(head).max() > 0.01  # the bundled take turns its head by several degrees
    np.testing.assert_allclose(_rotation(*(np.pi * head.T)), expected, atol=1e-6)


def test_cli_refuses_unmapped_rigs_and_misplaced_options_before_driving(sample, tmp_path, monkeypatch, capsys):
    import facedrive.animate

    def never(*args, **kwargs):
        raise AssertionError("the take was driven before the options were checked")

    monkeypatch.setattr(facedrive.animate, "animate_take", never)
    plain = tmp_path / "plain.npz"
    with np.load(sample["rig.npz"]) as data:
        np.savez(plain, names=[f"shape{k}" for k in range(len(data["names"]))], deltas=data["deltas"])
    cases = [(["--rig", str(plain), "-o", str(tmp_path / "c.csv"), "--curves", "livelink"], "no shape name maps"),
             (["-o", str(tmp_path / "c.glb"), "--curves", "livelink"], "--curves: applies to a rig's weights CSV"),
             (["--rig", str(sample["rig.npz"]), "-o", str(tmp_path / "c.csv"), "--curves-map", str(plain)],
              "--curves-map: maps rig shapes to ARKit curves for --curves livelink only")]
    for extra, message in cases:
        assert _animate(sample, *extra) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "c.csv").exists()
