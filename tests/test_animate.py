"""Driving whole takes: the animate pipeline and the ``facedrive animate`` command."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import facedrive as fd
from facedrive.animate import animate_take
from facedrive.motion import parse_frame_range
from facedrive.cli import main
from facedrive.motion import Take, load_bundled_take, write_c3d, write_take
from facedrive.export.gltf import GLB_MAX_TARGETS


@pytest.fixture(scope="module")
def synthetic():
    return load_bundled_take()


@pytest.fixture(scope="module")
def short(synthetic):
    """The first 2 s of the bundled take."""
    return synthetic.take.select(frames=slice(0, 60))


@pytest.fixture(scope="module")
def target_mesh(synthetic, face_model):
    return face_model.mesh(synthetic.target_neutral(face_model))


def _rms_per_frame(frames, truth):
    return np.sqrt(((frames - truth) ** 2).sum(axis=2).mean(axis=1))


def test_stabilised_retargeted_take_beats_the_undriven_mesh(synthetic, short, target_mesh, face_model):
    result = animate_take(target_mesh, short, synthetic.marker_map, neutral_frames="0:30")
    truth = synthetic.ground_truth(face_model, frames=slice(0, 60))
    driven = _rms_per_frame(result.frames, truth)
    undriven = _rms_per_frame(np.broadcast_to(target_mesh.vertices, truth.shape), truth)
    moving = undriven > 0.1  # frames where the face moves visibly
    assert moving.sum() > 10
    assert np.all(driven[moving] < 0.7 * undriven[moving])
    assert result.frames.dtype == np.float32 and result.stabilised and result.retargeted


def test_without_stabilisation_the_head_motion_ruins_the_result(synthetic, short, target_mesh, face_model):
    truth = synthetic.ground_truth(face_model, frames=slice(0, 60))
    good = animate_take(target_mesh, short, synthetic.marker_map, neutral_frames="0:30")
    bad = animate_take(target_mesh, short, synthetic.marker_map, neutral_frames="0:30", stabilise=False)
    assert _rms_per_frame(bad.frames, truth).mean() > 2 * _rms_per_frame(good.frames, truth).mean()


def test_exact_markers_on_the_mesh_are_reproduced_without_retargeting(face_model):
    # markers placed exactly on the driven mesh's vertices, in its units: no retargeting needed
    rng = np.random.default_rng(0)
    markers = np.concatenate([face_model.landmarks, rng.choice(11248, 100, replace=False)])
    markers = np.unique(markers)
    weights = np.zeros((5, len(face_model.expression_names)))
    weights[:, face_model.expression_names.index("jawOpen")] = np.linspace(0, 1, 5)
    frames = face_model.neutral + np.tensordot(weights, face_model.expressions, axes=1)
    take = Take(frames[:, markers], [f"m{i}" for i in markers], frame_rate=24.0, units="cm")
    mapping = {f"m{i}": int(i) for i in markers}
    result = animate_take(face_model.mesh(), take, mapping, stabilise=False, retarget=None, anchors="none")
    direct = fd.FaceDriver(face_model.mesh(), markers, dtype="float32").drive(frames[:, markers])
    np.testing.assert_allclose(result.frames, direct, atol=1e-4)


def test_missing_markers_and_empty_frames(synthetic, short, target_mesh):
    positions = short.positions.copy()
    positions[10] = np.nan  # every marker gone in frame 10
    holed = replace(short, positions=positions)
    result = animate_take(target_mesh, holed, synthetic.marker_map, neutral_frames="0:5")
    assert list(result.held_frames) == [10]
    np.testing.assert_array_equal(result.frames[10], result.frames[9])
    with pytest.raises(fd.FaceDriveError, match="cannot be solved"):
        animate_take(target_mesh, holed, synthetic.marker_map, neutral_frames="0:5", empty_frames="error")


def test_a_marker_missing_over_the_whole_neutral_takes_its_neutral_from_the_same_pose(synthetic, short, target_mesh):
    positions = short.positions.copy()
    positions[0:5, 7] = np.nan  # marker 7 gone over the neutral frames, seen in the rest of the opening hold
    holed = replace(short, positions=positions)
    reports = []
    result = animate_take(target_mesh, holed, synthetic.marker_map, neutral_frames="0:5", report=reports.append)
    whole = animate_take(target_mesh, short, synthetic.marker_map, neutral_frames="0:5")
    assert any(short.marker_names[7] in r and "nearest that pose" in r for r in reports), reports
    # the hold's other frames give marker 7's neutral to within the capture noise: RMS under 0.1 mm (measured 0.03)
    assert np.sqrt(((result.frames[20:] - whole.frames[20:]) ** 2).sum(axis=2).mean()) < 0.01
    positions[:, 7] = np.nan
    with pytest.raises(fd.FaceDriveError, match="missing in every frame of the take"):
        animate_take(target_mesh, replace(short, positions=positions), synthetic.marker_map, neutral_frames="0:5")


def test_gaps_longer_than_allowed_are_reported(synthetic, target_mesh):
    result = animate_take(target_mesh, synthetic.take, synthetic.marker_map, neutral_frames="0:30", max_gap_frames=15)
    assert not result.gaps.ok and all(g.length > 15 for g in result.gaps.gaps)


def test_frame_range_parsing():
    assert parse_frame_range("0:30", 100) == slice(0, 30)
    assert parse_frame_range("5", 100) == slice(5, 6)
    for bad in ("a:b", "50:40", "1:2:3"):
        with pytest.raises(fd.FaceDriveError, match="--neutral-frames"):
            parse_frame_range(bad, 100)


# ----------------------------------------------------------------------------- the command


@pytest.fixture
def files(tmp_path, synthetic, short, target_mesh):
    mesh = tmp_path / "head.obj"
    fd.save_mesh(mesh, target_mesh)
    take = tmp_path / "take.c3d"
    write_c3d(take, short)
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps(synthetic.marker_map))
    return {"dir": tmp_path, "mesh": mesh, "take": take, "map": mapping}


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_animate_writes_a_valid_glb_and_a_preview(files, capsys):
    from facedrive.export import gltf_validator_available, read_glb, validate_glb

    out, gif = files["dir"] / "anim.glb", files["dir"] / "anim.gif"
    code, stdout, err = _run(capsys, "animate", files["mesh"], files["take"], "--map", files["map"], "-o", out,
                             "--neutral-frames", "0:30", "--preview", gif)
    assert code == 0, err
    assert "frames/s" in err and "error against the exact frames" in err  # timings and reports: stderr
    # results on stdout, in the order they were written
    assert [line.split()[1] for line in stdout.splitlines()] == [str(out), str(gif)]
    animation = read_glb(out)
    assert animation.file_frames.shape == (60, 11248, 3)
    assert len(animation.times) == 60 and animation.times[1] == pytest.approx(1 / 30)
    assert gif.stat().st_size > 0
    if not gltf_validator_available():
        pytest.skip("the Khronos gltf-validator is not installed (set FACEDRIVE_GLTF_VALIDATOR)")
    report = validate_glb(out)
    assert report["issues"]["numErrors"] == 0


@pytest.mark.parametrize("form", ["npz", "raw", "raw+preview", "folder"])
def test_animate_writes_point_caches_and_frame_folders(files, capsys, form):
    from facedrive.export import read_point_cache

    out = files["dir"] / ({"npz": "anim.npz", "folder": "frames"}.get(form) or f"{form.replace('+', '_')}.raw")
    fmt = ["--frame-format", "ply"] if form == "folder" else []
    if form == "raw+preview":  # the preview needs every frame: the take is held, then written at once
        fmt = ["--preview", str(files["dir"] / "sheet.png")]
    code, _, err = _run(capsys, "animate", files["mesh"], files["take"], "--map", files["map"], "-o", out,
                        "--neutral-frames", "0:30", *fmt)
    assert code == 0, err
    if form == "npz":
        cache = np.load(out)
        assert cache["vertices"].shape == (60, 11248, 3) and float(cache["frame_rate"]) == 30.0
    elif form.startswith("raw"):
        frames, faces, rate = read_point_cache(out)
        assert frames.shape == (60, 11248, 3) and rate == 30.0 and faces.shape[0] > 0
        if (files["dir"] / "anim.npz").exists():  # the same frames as the NPZ written by the first case
            np.testing.assert_array_equal(frames, np.load(files["dir"] / "anim.npz")["vertices"])
    else:
        assert len(list(out.glob("frame_*.ply"))) == 60


def test_animate_bad_inputs_exit_2_and_write_nothing(files, capsys, synthetic, short):
    import re

    d = files["dir"]
    raw = files["take"].read_bytes()
    (d / "cut.c3d").write_bytes(raw[: len(raw) // 2])
    (d / "junk.c3d").write_bytes(b"not a c3d file at all" * 50)
    wrong = dict(synthetic.marker_map)
    wrong["no_such_marker"] = 5
    (d / "extra_map.json").write_text(json.dumps(wrong))
    outside = dict(synthetic.marker_map)
    outside[next(iter(outside))] = 999999
    (d / "outside_map.json").write_text(json.dumps(outside))
    np.save(d / "norate.npy", short.positions)
    empty = short.positions.copy()
    empty[3] = np.nan
    write_take(d / "empty.npz", replace(short, positions=empty))
    cases = [
        ([d / "cut.c3d", "--map", files["map"]], "cut.c3d"),
        ([d / "junk.c3d", "--map", files["map"]], "junk.c3d"),
        ([files["take"], "--map", d / "extra_map.json"], "no_such_marker"),
        ([files["take"], "--map", d / "outside_map.json"], "999999"),
        ([d / "norate.npy", "--map", files["map"], "--units", "mm"], "frame rate"),
        ([d / "empty.npz", "--map", files["map"], "--empty-frames", "error"], "cannot be solved"),
        ([files["take"], "--map", files["map"], "--neutral-frames", "x"], "--neutral-frames"),
    ]
    for argv, match in cases:
        before = sorted(p.name for p in d.iterdir())
        code, _, err = _run(capsys, "animate", files["mesh"], *argv, "-o", d / "out.glb")
        lines = err.strip().splitlines()
        assert code == 2, (argv, err)
        assert lines and lines[-1].startswith("facedrive: error:") and re.search(match, lines[-1]), err
        assert "Traceback" not in err
        assert sorted(p.name for p in d.iterdir()) == before


def test_animate_writes_a_usd_point_cache_with_every_frame(files, capsys):
    pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core)")
    from facedrive.export import read_point_cache, read_usd

    usd, npz = files["dir"] / "anim.usdc", files["dir"] / "exact.npz"
    for out in (usd, npz):
        code, _, err = _run(capsys, "animate", files["mesh"], files["take"], "--map", files["map"], "-o", out,
                            "--neutral-frames", "0:30", "--quiet")
        assert code == 0 and err == "", err  # --quiet: nothing on stderr
    frames, rate = read_usd(usd)
    exact, _, _ = read_point_cache(npz)
    assert rate == 30.0
    np.testing.assert_array_equal(frames, exact)


def test_animate_fits_a_rig_into_named_targets_and_a_weights_csv(files, capsys, face_model):
    from facedrive.export import read_glb

    rig = files["dir"] / "rig.npz"
    np.savez(rig, names=np.array(face_model.expression_names), deltas=face_model.expressions.astype(np.float32))
    glb, csv = files["dir"] / "rig.glb", files["dir"] / "weights.csv"
    for out in (glb, csv):
        code, _, err = _run(capsys, "animate", files["mesh"], files["take"], "--map", files["map"], "-o", out,
                            "--neutral-frames", "0:30", "--rig", rig)
        assert code == 0, err
        assert "rig fit: 53 shapes" in err and "error against the driven frames" in err
    animation = read_glb(glb)
    assert animation.target_names == tuple(face_model.expression_names)
    assert animation.weights.shape == (60, 53) and animation.weights.min() >= 0 and animation.weights.max() <= 1
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert csv.read_text().splitlines()[0] == ",".join(["frame", "time_s", *face_model.expression_names])
    np.testing.assert_allclose(table[:, 2:], animation.weights, atol=1e-5)


def test_animate_glb_target_count_on_request(files, capsys):
    from facedrive.export import read_glb

    out = files["dir"] / "four.glb"
    code, _, err = _run(capsys, "animate", files["mesh"], files["take"], "--map", files["map"], "-o", out,
                        "--neutral-frames", "0:30", "--glb-targets", "4", "--glb-encoding", "float")
    assert code == 0, err
    assert len(read_glb(out).target_names) == 5


def test_animate_option_errors_name_the_flag_before_reading_the_take(files, capsys):
    d = files["dir"]
    missing_take = d / "no_such_take.c3d"  # never read: the options are refused first
    cases = [
        (["-o", d / "x.glb", "--glb-max-targets", "0"], "--glb-max-targets"),
        (["-o", d / "x.glb", "--glb-targets", "-1"], "--glb-targets"),
        (["-o", d / "x.glb", "--glb-targets", "200"], f"--glb-max-targets {GLB_MAX_TARGETS}"),
        (["-o", d / "x.glb", "--glb-error-scale", "-2"], "--glb-error-scale"),
        (["-o", d / "x.npz", "--glb-targets", "3"], "--glb-targets: applies to GLB and FBX output only"),
        (["-o", d / "x.fbx", "--glb-encoding", "float"], "--glb-encoding: applies to GLB output only"),
        (["-o", d / "x.csv"], "needs --rig"),
        (["-o", d / "x.npz", "--rig", d / "rig.npz"], "--rig"),
        (["-o", d / "x.npz", "--frame-format", "obj"], "--frame-format"),
        (["-o", d / "x.glb", "--preview", d / "x.avi"], "unknown output format"),
        (["-o", d / "x.abc"], "unknown output"),
        (["-o", d / "x.fbx", "--blender", d / "no-blender"], "--blender"),
        (["-o", d / "x.glb", "--blender", d / "no-blender"], "--blender: applies to FBX output only"),
        (["-o", d / "x.glb", "--curves", "livelink"], "--curves: applies to a rig's weights CSV"),
        (["-o", d / "x.csv", "--rig", d / "rig.npz", "--curves-map", d / "m.json"], "--curves-map"),
        # the accepted forms are listed: auto, the policies by name, frames
        (["-o", d / "x.npz", "--neutral-frames", "banana"], "expected auto, a policy (shape, shape+density"),
    ]
    for argv, match in cases:
        before = sorted(p.name for p in d.iterdir())
        code, _, err = _run(capsys, "animate", files["mesh"], missing_take, "--map", files["map"], *argv)
        assert code == 2 and match in err and "no_such_take" not in err, (argv, err)
        assert sorted(p.name for p in d.iterdir()) == before


def test_animate_refuses_to_overwrite_its_input(files, capsys):
    code, _, err = _run(capsys, "animate", files["mesh"], files["take"], "--map", files["map"], "-o", files["take"])
    assert code == 2 and ("unknown output" in err or "same file" in err)


def test_stabilise_then_repose_recovers_a_known_head_motion(face_model):
    from scipy.spatial.transform import Rotation

    from facedrive.datasets import static_vertices

    rng = np.random.default_rng(1)
    stable = static_vertices(face_model, count=8)
    face = np.unique(np.concatenate([face_model.landmarks, rng.choice(9409, 150, replace=False)]))
    face = np.setdiff1d(face, stable)
    markers = np.concatenate([face, stable])
    names = [f"face_{i}" for i in face] + [f"head_{i}" for i in stable]
    weights = np.zeros((6, len(face_model.expression_names)))
    weights[:, face_model.expression_names.index("jawOpen")] = np.linspace(0, 0.8, 6)
    truth = face_model.neutral + np.tensordot(weights, face_model.expressions, axes=1)
    R = Rotation.from_euler("xyz", rng.uniform(-8, 8, (6, 3)), degrees=True).as_matrix()
    R[0] = np.eye(3)  # the reference pose is the first frame
    t = rng.uniform(-2, 2, (6, 3))
    t[0] = 0
    moved = np.einsum("fij,fnj->fni", R, truth) + t[:, None]
    take = Take(moved[:, markers], names, frame_rate=30.0, units="cm")
    mapping = {n: int(v) for n, v in zip(names, markers, strict=True)}
    common = dict(stable_markers=[f"head_{i}" for i in stable], retarget=None, dtype="float64", anchors="none")
    still = animate_take(face_model.mesh(), take, mapping, **common)
    posed = animate_take(face_model.mesh(), take, mapping, repose_head=True, **common)
    exact = fd.FaceDriver(face_model.mesh(), markers).drive(truth[:, markers])
    np.testing.assert_allclose(still.frames, exact, atol=1e-6)  # the head motion is removed exactly
    np.testing.assert_allclose(posed.frames, np.einsum("fij,fnj->fni", R, exact) + t[:, None], atol=1e-6)


# ----------------------------------------------------------------------------- automatic choices (issue 7)


def test_scaling_none_retargets_at_scale_one_unlike_off(synthetic, short, target_mesh):
    moved = replace(short, positions=short.positions + np.array([300.0, 0.0, 0.0]))  # actor 30 cm off the mesh
    common = dict(neutral_frames="0:30", anchors="none", align=False)
    none = animate_take(target_mesh, moved, synthetic.marker_map, retarget="none", **common)
    off = animate_take(target_mesh, moved, synthetic.marker_map, retarget=None, **common)
    markers = none.markers
    # displacements carried onto the mesh: the driven markers stay near their vertices
    assert np.abs(none.frames[:, markers] - target_mesh.vertices[markers]).max() < 10.0
    # positions taken as they are: the driven markers follow the (offset) take
    assert np.abs(off.frames[:, markers] - target_mesh.vertices[markers]).max() > 20.0


def test_repose_without_stabilise_is_refused_before_any_work(target_mesh, short):
    with pytest.raises(fd.FaceDriveError, match="repose_head"):
        animate_take(target_mesh, short, {"no such marker": 0}, stabilise=False, repose_head=True)


@pytest.fixture(scope="module")
def complete(synthetic):
    """40 frames of the bundled take with every marker present (the baselines need them all)."""
    whole = np.flatnonzero(synthetic.take.present.all(axis=1))
    return synthetic.take.select(frames=whole[:40])


def test_auto_choices_are_reported_and_baselines_drive_with_anchors(synthetic, complete, target_mesh):
    short = complete
    said = []
    result = animate_take(target_mesh, short, synthetic.marker_map, stable_markers="auto", method="rbf",
                          report=said.append)
    assert [c.split(" (auto)")[0] for c in result.choices] == ["stable markers", "neutral frames", "anchors"]
    assert said == result.choices and len(result.anchors) > 0
    # anchors are extra rest markers for a baseline: they do not move
    np.testing.assert_allclose(result.frames[:, result.anchors], np.broadcast_to(
        target_mesh.vertices[result.anchors], (short.n_frames, len(result.anchors), 3)), atol=1e-6)
    regions = animate_take(target_mesh, short, synthetic.marker_map, retarget="region", neutral_frames="0:30",
                           anchors="none")
    assert any(c.startswith("regions (auto)") for c in regions.choices)


def test_animate_command_region_scaling_and_a_baseline_method(tmp_path, synthetic, complete, target_mesh):
    take = complete
    write_take(tmp_path / "t.c3d", take)
    (tmp_path / "map.json").write_text(json.dumps(synthetic.marker_map))
    fd.save_mesh(tmp_path / "head.obj", target_mesh)
    base = ["animate", str(tmp_path / "head.obj"), str(tmp_path / "t.c3d"), "--map", str(tmp_path / "map.json")]
    assert main([*base, "-o", str(tmp_path / "a.npz"), "--scaling", "region", "--method", "biharmonic"]) == 0
    (tmp_path / "regions.json").write_text(json.dumps({"all": list(synthetic.marker_map)}))
    assert main([*base, "-o", str(tmp_path / "b.npz"), "--scaling", "region", "--regions",
                 str(tmp_path / "regions.json")]) == 0
    assert main([*base, "-o", str(tmp_path / "c.npz"), "--regions", str(tmp_path / "regions.json")]) == 2
    assert not (tmp_path / "c.npz").exists()


def _long_take(synthetic, n_frames, names, up_axis="y", seed=0):
    """The bundled take's markers ``names``, repeated to ``n_frames``, with 2 % of samples missing."""
    base = synthetic.take.select(markers=names)
    positions = np.tile(base.positions, (-(-n_frames // base.n_frames), 1, 1))[:n_frames].copy()
    positions[np.random.default_rng(seed).random(positions.shape[:2]) < 0.02] = np.nan
    return Take(positions, list(names), frame_rate=base.frame_rate, units=base.units, up_axis=up_axis)


@pytest.mark.parametrize("in_take, up_axis, retarget, stable", [(41, "z", "region", "auto"),
                                                                 (100, "y", "global", slice(17, 23))])
def test_a_consumed_take_is_prepared_in_place_to_the_same_bits(synthetic, target_mesh, in_take, up_axis, retarget,
                                                               stable):
    """consume=True converts, stabilises and retargets in the take's own array; nothing else changes."""
    from facedrive.animate import TakePreparation, prepare_take

    names = synthetic.take.marker_names
    mapping = {n: synthetic.marker_map[n] for n in names[:41]}  # every marker of the take, or a subset
    take = _long_take(synthetic, 8193, names[:in_take], up_axis)  # whole blocks of frames and one more
    kept = take.positions.copy()
    preparation = TakePreparation(neutral_frames="0:30", retarget=retarget,
                                  stable_markers=stable if stable == "auto" else names[stable])
    plain = prepare_take(target_mesh, take, mapping, preparation)
    assert np.array_equal(take.positions, kept, equal_nan=True)  # not consumed: left as it was
    consumed = prepare_take(target_mesh, take, mapping, preparation, consume=True)
    assert np.array_equal(consumed.positions, plain.positions, equal_nan=True)
    assert consumed.gaps.gaps == plain.gaps.gaps and consumed.choices == plain.choices
    assert np.array_equal(consumed.gaps.missing_fraction, plain.gaps.missing_fraction)
    assert np.array_equal(consumed.shown, plain.shown)
    assert np.shares_memory(consumed.positions, take.positions) == (in_take == 41)  # all mapped: no copy at all
    assert consumed.stabilisation is None and plain.stabilisation is not None


@pytest.mark.heavy
def test_preparing_a_consumed_take_holds_no_second_copy_of_it(synthetic, target_mesh):
    """Peak memory of prepare_take(consume=True) grows with the take by its head poses, not by a copy.

    numpy reports its buffers to tracemalloc. The take exists before tracing starts, so the
    traced peak is what the preparation adds; its growth per frame between two lengths must
    stay under a quarter of the take's own bytes plus the per-frame head pose and frame index
    (about 115 bytes); any whole-take copy (984 bytes a frame here) fails it.
    """
    import tracemalloc

    from facedrive.animate import TakePreparation, prepare_take

    names = synthetic.take.marker_names[:41]
    mapping = {n: synthetic.marker_map[n] for n in names}
    peaks = {}
    for n_frames in (8192, 24576):
        take = _long_take(synthetic, n_frames, names)
        tracemalloc.start()
        try:
            prepare_take(target_mesh, take, mapping, TakePreparation(neutral_frames="0:30"), consume=True)
            peaks[n_frames] = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    growth = (peaks[24576] - peaks[8192]) / (24576 - 8192)
    take_bytes = len(names) * 3 * 8
    assert growth < 0.25 * take_bytes + 128, f"{growth:.0f} bytes/frame against the take's {take_bytes}"


def test_the_prior_weight_is_chosen_by_the_takes_leave_one_out(face_model):
    """A prior that explains the take is used (finite lambda, lower LOO); one of unrelated noise is dropped (inf)."""
    markers = np.unique(face_model.landmarks[::4])
    weights = np.zeros((6, len(face_model.expression_names)))
    weights[:, face_model.expression_names.index("jawOpen")] = np.linspace(0, 1, 6)
    frames = face_model.neutral + np.tensordot(weights, face_model.expressions, axes=1)
    take = Take(frames[:, markers], [f"m{i}" for i in markers], 30.0, units="cm")
    mapping = {f"m{i}": int(i) for i in markers}
    options = dict(stabilise=False, retarget=None, anchors="none", neutral_frames="0:1")
    said = []
    result = animate_take(face_model.mesh(), take, mapping, prior=face_model.expressions[:30], report=said.append,
                          **options)
    chosen = [s for s in said if s.startswith("prior: lambda")]
    assert len(chosen) == 1 and "by the take's leave-one-marker-out" in chosen[0] and "not used" not in chosen[0]
    assert result.driver.prior is not None and np.isfinite(result.driver.prior.lam)
    noise = np.random.default_rng(0).standard_normal((4, face_model.mesh().n_vertices, 3)) * 0.05
    said = []
    result = animate_take(face_model.mesh(), take, mapping, prior=noise, report=said.append, **options)
    assert any("not used" in s for s in said) and result.driver.prior is None
