"""Cleaning takes (facedrive.clean): corruption found and repaired, untouched samples kept, bad takes refused."""

from __future__ import annotations

import json

import numpy as np
import pytest

from facedrive.cli import main
from facedrive.clean import _Frames, clean_take
from facedrive.errors import FaceDriveError
from facedrive.motion import Take, load_bundled_take, write_take

OPTIONS = dict(neutral_frames="0:30")


@pytest.fixture(scope="module")
def bundled(face_model):
    synthetic = load_bundled_take()
    mesh = face_model.mesh(synthetic.target_neutral())
    take = synthetic.take.select(frames=slice(0, 150))
    return mesh, take, synthetic.marker_map


def _with(take, positions, names=None):
    return Take(positions, names or list(take.marker_names), take.frame_rate, units=take.units,
                up_axis=take.up_axis, source="corrupted")


def test_the_frames_map_is_animates_preparation_and_inverts(bundled):
    from facedrive.animate import TakePreparation, prepare_take
    from facedrive.motion import resolve_marker_map

    mesh, take, mapping = bundled
    prepared = prepare_take(mesh, take, mapping, TakePreparation(**OPTIONS))
    columns, _ = resolve_marker_map(take, mapping, mesh)
    frames_map = _Frames(take, "cm", "y", prepared)
    f, j = np.nonzero(np.isfinite(take.positions[:, columns]).all(axis=2))
    y = frames_map.to_mesh(take.positions[f, columns[j]], f, j)
    np.testing.assert_allclose(y, prepared.positions[f, j], atol=1e-9)
    np.testing.assert_allclose(frames_map.to_take(y, f, j), take.positions[f, columns[j]], atol=1e-9)


def test_injected_corruption_is_found_and_repaired(bundled):
    mesh, take, mapping = bundled
    names = take.marker_names
    a, b = names.index("lm_jaw_03"), names.index("lm_jaw_04")  # neighbours on the jaw line
    spiked, gap, cut = names.index("lm_nose_02"), names.index("lm_brow_l_02"), names.index("lm_mouth_08")
    original = take.positions
    p = original.copy()
    p[60:90, a], p[60:90, b] = original[60:90, b], original[60:90, a]
    p[100, spiked] += [9.0, -6.0, 5.0]  # 12 mm
    p[70:100, gap] = np.nan
    unlabelled = np.full((take.n_frames, 1, 3), np.nan)
    unlabelled[110:140, 0] = original[110:140, cut]
    p[110:140, cut] = np.nan
    dirty = _with(take, np.concatenate([p, unlabelled], axis=1), [*names, "*7"])
    result = clean_take(mesh, dirty, mapping, **OPTIONS)
    found = {(e["kind"], e["marker"], e.get("partner")): e for e in result.events}
    assert ("swap", "lm_jaw_03", "lm_jaw_04") in found or ("swap", "lm_jaw_04", "lm_jaw_03") in found
    assert ("spike", "lm_nose_02", None) in found and found["spike", "lm_nose_02", None]["start"] == 100
    assert ("relabelled", "lm_mouth_08", "*7") in found
    assert ("gap", "lm_brow_l_02", None) in found
    assert found["gap", "lm_brow_l_02", None]["expected_error_mm"] > 0
    cleaned = result.take.positions
    assert cleaned.shape == dirty.positions.shape and result.take.marker_names == dirty.marker_names
    np.testing.assert_array_equal(cleaned[60:90, [a, b]], original[60:90, [a, b]])  # exchanged back, exactly
    np.testing.assert_array_equal(cleaned[110:140, cut], original[110:140, cut])  # the measured points
    assert np.isnan(cleaned[110:140, -1]).all()  # moved, not copied
    assert np.linalg.norm(cleaned[100, spiked] - original[100, spiked]) < 3.0  # mm, against 12 mm of spike
    fill = np.linalg.norm(cleaned[70:100, gap] - original[70:100, gap], axis=1)
    assert np.isfinite(fill).all() and fill.max() < 5.0
    # every sample the cleaning did not change is the input's, bit for bit
    kept = ~result.changed
    np.testing.assert_array_equal(cleaned[kept], dirty.positions[kept])


def test_a_slip_is_corrected_by_its_offset(bundled):
    mesh, take, mapping = bundled
    j = take.marker_names.index("cheek_r_1")
    p = take.positions.copy()
    p[80:, j] += [0.0, 5.0, 3.0]  # 5.8 mm, the head is still in the bundled take
    result = clean_take(mesh, _with(take, p), mapping, **OPTIONS)
    slips = [e for e in result.events if e["kind"] == "slip"]
    assert [e["marker"] for e in slips] == ["cheek_r_1"] and abs(slips[0]["start"] - 80) <= 3
    after = np.linalg.norm(result.take.positions[85:, j] - take.positions[85:, j], axis=1)
    assert np.nanmedian(after) < 2.0


def test_a_clean_take_is_left_nearly_alone(bundled):
    mesh, take, mapping = bundled
    result = clean_take(mesh, take, mapping, fill_gaps=False, **OPTIONS)
    measured = np.isfinite(take.positions).all(axis=2)
    assert result.changed[measured].mean() < 0.01
    np.testing.assert_array_equal(result.take.positions[~result.changed], take.positions[~result.changed])


def test_a_marker_wrong_in_most_frames_is_refused(bundled):
    mesh, take, mapping = bundled
    j = take.marker_names.index("lm_nose_02")
    p = take.positions.copy()
    p[:, j] += np.random.default_rng(0).normal(scale=15.0, size=(take.n_frames, 3))
    with pytest.raises(FaceDriveError, match="too corrupt.*lm_nose_02"):
        clean_take(mesh, _with(take, p), mapping, **OPTIONS)


def test_clean_command_writes_the_take_and_report(tmp_path, bundled):
    from facedrive.mesh import save_mesh
    from facedrive.motion import read_take
    from facedrive.motion.markers import write_marker_map

    mesh, take, mapping = bundled
    p = take.positions.copy()
    j = take.marker_names.index("lm_nose_02")
    p[100, j] += [9.0, -6.0, 5.0]
    write_take(tmp_path / "t.c3d", _with(take, p))
    save_mesh(tmp_path / "head.obj", mesh)
    write_marker_map(tmp_path / "map.json", mapping)
    base = ["clean", str(tmp_path / "head.obj"), str(tmp_path / "t.c3d"), "--map", str(tmp_path / "map.json"),
            "--neutral-frames", "0:30"]
    assert main([*base, "-o", str(tmp_path / "c.trc"), "--report", str(tmp_path / "r.json")]) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert any(e["kind"] == "spike" and e["marker"] == "lm_nose_02" for e in report["events"])
    cleaned = read_take(tmp_path / "c.trc")
    assert cleaned.marker_names == take.marker_names and cleaned.units == take.units
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.trc", "head.obj", "map.json", "r.json", "t.c3d"]
    assert main([*base, "-o", str(tmp_path / "t.c3d")]) == 2  # never the input
    assert main([*base, "-o", str(tmp_path / "c.obj")]) == 2
    assert main([*base, "-o", str(tmp_path / "c2.npz"), "--report", str(tmp_path / "r.txt")]) == 2


def test_animate_clean_drives_the_cleaned_take(tmp_path, bundled, capsys):
    from facedrive.mesh import save_mesh
    from facedrive.motion.markers import write_marker_map

    mesh, take, mapping = bundled
    write_take(tmp_path / "t.c3d", take.select(frames=slice(0, 80)))
    save_mesh(tmp_path / "head.obj", mesh)
    write_marker_map(tmp_path / "map.json", mapping)
    assert main(["animate", str(tmp_path / "head.obj"), str(tmp_path / "t.c3d"), "--map", str(tmp_path / "map.json"),
                 "--neutral-frames", "0:30", "-o", str(tmp_path / "out.npz"), "--clean"]) == 0
    assert "cleaned" in capsys.readouterr().err and (tmp_path / "out.npz").exists()


def test_a_swap_is_exchanged_back_over_exactly_its_frames(bundled):
    mesh, take, mapping = bundled
    names = take.marker_names
    a, b = names.index("lm_mouth_03"), names.index("lm_mouth_04")
    original = take.positions
    p = original.copy()
    p[40:52, a], p[40:52, b] = original[40:52, b], original[40:52, a]
    result = clean_take(mesh, _with(take, p), mapping, **OPTIONS)
    swaps = [e for e in result.events if e["kind"] == "swap"]
    assert [(e["start"], e["end"], {e["marker"], e["partner"]}) for e in swaps] == [
        (40, 51, {"lm_mouth_03", "lm_mouth_04"})]
    np.testing.assert_array_equal(result.take.positions[:, [a, b]], original[:, [a, b]])


def test_fast_motion_of_a_region_is_no_spike(bundled):
    # the bundled take's mouth moves fast in places (its markers leave their lines together): no corruption
    mesh, take, mapping = bundled
    result = clean_take(mesh, take, mapping, fill_gaps=False, **OPTIONS)
    assert [e for e in result.events if e["kind"] in ("spike", "swap", "slip")] == []


def test_the_rigid_neighbour_fill_carries_a_rigidly_moving_marker_exactly():
    from facedrive.clean import _relational
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    shape = rng.normal(size=(6, 3))
    rotations = Rotation.from_rotvec(np.linspace(0, 0.6, 40)[:, None] * [0.2, 1.0, 0.3]).as_matrix()
    Y = np.einsum("fij,kj->fki", rotations, shape) + np.linspace(0, 2, 40)[:, None, None]
    usable = np.ones(Y.shape[:2], dtype=bool)
    usable[10:30, 0] = False
    fill = _relational(Y, 0, 10, 29, [1, 2, 3, 4, 5], usable)
    np.testing.assert_allclose(fill, Y[10:30, 0], atol=1e-9)
    assert _relational(Y, 0, 10, 29, [1, 2], usable) is None  # two points fix no rotation


def test_a_slip_over_most_of_the_take_starts_on_its_frame_and_is_nobody_elses(bundled):
    # three quarters of the take slipped: the marker's scale about one median is inflated, and the first slipped
    # frames must not be left over as spikes; its neighbours' predictions step too, but they did not slip
    mesh, take, mapping = bundled
    j = take.marker_names.index("cheek_r_1")
    p = take.positions.copy()
    p[40:, j] += [0.0, 4.0, 2.0]  # 4.5 mm
    result = clean_take(mesh, _with(take, p), mapping, **OPTIONS)
    assert [(e["kind"], e["marker"], e["start"]) for e in result.events if e["kind"] != "gap"] == [
        ("slip", "cheek_r_1", 40)]
    slip = next(e for e in result.events if e["kind"] == "slip")
    assert abs(slip["size_mm"] - 4.47) < 0.5


def test_a_spike_is_one_motion_only_with_a_neighbour_as_short():
    from facedrive.clean import _moves_with_others

    n = 30
    suspected = np.zeros((n, 4), dtype=bool)
    r = np.zeros((n, 4, 3))
    suspected[5, 0], r[5, 0] = True, [6.0, 1.0, 0.0]  # the spike
    suspected[:, 1], r[:, 1] = True, [5.0, 0.0, 0.0]  # a neighbour off over the whole take, the same way
    frames = np.array([5])
    assert _moves_with_others(0, frames, suspected, r)  # the rule without neighbourhood or length
    assert not _moves_with_others(0, frames, suspected, r, neighbours=[1, 2], longest=3)
    suspected[5, 2], r[5, 2] = True, [5.5, 2.0, 0.5]  # a neighbour off in the same frame only: a blink
    assert _moves_with_others(0, frames, suspected, r, neighbours=[1, 2], longest=3)
    assert not _moves_with_others(0, frames, suspected, r, neighbours=[1, 3], longest=3)  # 2 is across the face


def test_a_residual_that_grows_and_fades_is_no_jump():
    from facedrive.clean import _residual_jumps

    n = 40
    t = np.arange(n)
    r = np.zeros((n, 1, 3))
    r[:, 0, 0] = 10.0 * np.exp(-((t - 20) / 6.0) ** 2)  # the model's own error over an expression, mm
    scale, frame_scale = np.array([1.0]), np.ones(n)
    assert not _residual_jumps(0, 19, 21, r, scale, frame_scale, 4.0)
    r[20, 0] += [0.0, 8.0, 0.0]  # a reflection
    assert _residual_jumps(0, 19, 21, r, scale, frame_scale, 4.0)
    assert _residual_jumps(0, 38, 39, np.concatenate([r[:38], r[20:22]]), scale, frame_scale, 4.0)  # at the end
