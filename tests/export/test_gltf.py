"""glTF export: valid files, morph targets that rebuild every frame, sequences and point caches."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.export import read_glb, write_glb, write_obj_sequence, write_point_cache
from facedrive.export.validate import gltf_validator_available, validate_glb
from facedrive.mesh import load_mesh

needs_validator = pytest.mark.skipif(
    not gltf_validator_available(),
    reason="node or the gltf-validator npm package is absent "
    "(npm install --prefix DIR gltf-validator; export FACEDRIVE_GLTF_VALIDATOR=DIR)",
)


def _face_animation(model, n_frames: int = 12) -> np.ndarray:
    """Jaw, smile and blink curves plus a head turn: nonlinear in the vertices."""
    t = np.linspace(0.0, 1.0, n_frames)
    names = model.expression_names
    weights = np.zeros((n_frames, len(names)))
    weights[:, names.index("jawOpen")] = np.sin(np.pi * t) ** 2
    weights[:, names.index("mouthSmile_L")] = np.clip(np.sin(2 * np.pi * t), 0, None)
    weights[:, names.index("eyeBlink_L")] = np.exp(-(((t - 0.5) / 0.1) ** 2))
    frames = model.neutral[None] + np.tensordot(weights, model.expressions, axes=1)
    angle = np.deg2rad(8.0) * np.sin(2 * np.pi * t)
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.zeros((n_frames, 3, 3))
    rotation[:, 0, 0], rotation[:, 0, 2], rotation[:, 1, 1] = c, s, 1.0
    rotation[:, 2, 0], rotation[:, 2, 2] = -s, c
    return np.einsum("fij,fnj->fni", rotation, frames)


def _document(path) -> dict:
    data = path.read_bytes()
    return json.loads(data[20 : 20 + struct.unpack_from("<I", data, 12)[0]])


def _rebuild_with_pygltflib(path):
    """Frames rebuilt by an independent reader: base + sum_k w_fk * target_k."""
    pygltflib = pytest.importorskip("pygltflib")
    gltf = pygltflib.GLTF2().load(str(path))
    blob = gltf.binary_blob()

    def read(index, width):
        accessor = gltf.accessors[index]
        view = gltf.bufferViews[accessor.bufferView]
        start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
        return np.frombuffer(blob, np.float32, accessor.count * width, start).reshape(accessor.count, width)

    primitive = gltf.meshes[0].primitives[0]
    base = read(primitive.attributes.POSITION, 3).astype(np.float64)
    targets = np.stack([read(t["POSITION"] if isinstance(t, dict) else t.POSITION, 3) for t in primitive.targets])
    sampler = gltf.animations[0].samplers[0]
    times = read(sampler.input, 1).ravel()
    weights = read(sampler.output, 1).reshape(len(times), len(targets))
    return gltf, base[None] + np.tensordot(weights.astype(np.float64), targets.astype(np.float64), axes=1)


@pytest.fixture(scope="module")
def face_glb(tmp_path_factory, face_model):
    frames = _face_animation(face_model)
    path = tmp_path_factory.mktemp("glb") / "face.glb"
    report = write_glb(path, face_model.mesh(), frames, 24.0, tolerance=0.01, meters_per_unit=0.01)
    return path, report, frames


def test_face_animation_rebuilds_within_tolerance(face_glb):
    path, report, frames = face_glb
    assert report.tolerance_met and report.max_error <= 0.01
    assert 2 <= report.n_targets < 64  # compressed, not one target per frame
    gltf, rebuilt = _rebuild_with_pygltflib(path)
    errors = np.linalg.norm(rebuilt - frames, axis=2)
    assert errors.max() <= 0.01
    np.testing.assert_allclose(errors.max(), report.max_error, rtol=1e-6, atol=1e-9)
    ours = read_glb(path)
    np.testing.assert_allclose(ours.frames, rebuilt, atol=1e-9)
    np.testing.assert_allclose(ours.times, np.arange(len(frames)) / 24.0, atol=1e-6)


def test_face_glb_layout_follows_the_spec(face_glb, face_model):
    path, report, frames = face_glb
    data = path.read_bytes()
    assert struct.unpack_from("<III", data) == (0x46546C67, 2, len(data))
    assert len(data) == report.file_bytes
    doc = _document(path)
    primitive = doc["meshes"][0]["primitives"][0]
    accessors = doc["accessors"]
    k = len(primitive["targets"])
    assert k == report.n_targets == len(doc["meshes"][0]["extras"]["targetNames"]) == len(doc["meshes"][0]["weights"])
    for target in primitive["targets"]:
        assert "min" in accessors[target["POSITION"]] and "max" in accessors[target["POSITION"]]
    assert "min" in accessors[primitive["attributes"]["POSITION"]]
    assert accessors[primitive["attributes"]["POSITION"]]["count"] == face_model.n_vertices
    sampler = doc["animations"][0]["samplers"][0]
    assert sampler["interpolation"] == "LINEAR"
    assert doc["animations"][0]["channels"][0]["target"] == {"node": 0, "path": "weights"}
    assert accessors[sampler["output"]]["count"] == len(frames) * k
    assert doc["nodes"][0]["scale"] == [0.01, 0.01, 0.01]
    animation = read_glb(path)
    # one glTF vertex per mesh vertex, in order; quads split as mesh.triangles() does
    np.testing.assert_allclose(animation.positions, face_model.neutral, atol=1e-5)
    np.testing.assert_array_equal(animation.triangles, face_model.mesh().triangles())
    # every weight in the default shape-key slider range; the offset target held at 1
    assert animation.weights.min() >= 0.0 and animation.weights.max() <= 1.0
    assert animation.target_names[0] == "offset"
    np.testing.assert_array_equal(animation.weights[:, 0], 1.0)


@needs_validator
def test_face_glb_passes_the_khronos_validator(face_glb):
    report = validate_glb(face_glb[0])
    issues = report["issues"]
    assert issues["numErrors"] == 0, issues["messages"]
    assert issues["numWarnings"] == 0, issues["messages"]
    assert report["info"]["hasMorphTargets"] and report["info"]["animationCount"] == 1


@needs_validator
def test_validator_flags_a_broken_file(face_glb, tmp_path):
    # drop the min/max the spec requires on a morph target: the validator must object
    data = face_glb[0].read_bytes()
    json_length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20 : 20 + json_length])
    target = doc["meshes"][0]["primitives"][0]["targets"][0]["POSITION"]
    del doc["accessors"][target]["min"], doc["accessors"][target]["max"]
    text = json.dumps(doc).encode()
    text += b" " * ((-len(text)) % 4)
    binary = data[20 + json_length :]
    broken = struct.pack("<III", 0x46546C67, 2, 20 + len(text) + len(binary)) + struct.pack("<II", len(text), 0x4E4F534A)
    (tmp_path / "broken.glb").write_bytes(broken + text + binary)
    assert validate_glb(tmp_path / "broken.glb")["issues"]["numErrors"] > 0


def test_exact_rank_gives_offset_plus_one_target_per_mode(grid, tmp_path):
    rng = np.random.default_rng(1)
    modes = rng.normal(size=(2, grid.n_vertices, 3))
    curves = np.stack([np.sin(np.linspace(0, 3, 9)), np.linspace(-1, 2, 9) ** 2], axis=1)
    frames = grid.vertices + np.tensordot(curves, modes, axes=1)
    report = write_glb(tmp_path / "rank2.glb", grid, frames, 30.0, tolerance=1e-4)
    assert report.n_targets == 3
    assert report.max_error < 1e-5
    np.testing.assert_allclose(read_glb(tmp_path / "rank2.glb").frames, frames, atol=1e-5)


def test_a_still_pose_needs_only_the_offset_target(grid, tmp_path):
    pose = grid.vertices + [0.0, 0.0, 0.25]
    report = write_glb(tmp_path / "still.glb", grid, np.stack([pose] * 4), 30.0)
    assert report.n_targets == 1
    np.testing.assert_allclose(read_glb(tmp_path / "still.glb").frames, np.stack([pose] * 4), atol=1e-6)
    single = write_glb(tmp_path / "one.glb", grid, pose, 30.0)  # an (N, 3) array is one frame
    assert single.n_frames == 1 and single.n_targets == 1


@needs_validator
def test_small_files_validate_too(grid, tmp_path):
    rng = np.random.default_rng(2)
    frames = grid.vertices + 0.05 * rng.normal(size=(5, grid.n_vertices, 3))
    for name, kwargs in {"plain.glb": {}, "no_normals.glb": {"morph_normals": False}, "one.glb": {}}.items():
        data = frames[:1] if name == "one.glb" else frames
        write_glb(tmp_path / name, grid, data, 10.0, **kwargs)
        issues = validate_glb(tmp_path / name)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, (name, issues["messages"])
    targets = _document(tmp_path / "no_normals.glb")["meshes"][0]["primitives"][0]["targets"]
    assert all(set(t) == {"POSITION"} for t in targets)
    targets = _document(tmp_path / "plain.glb")["meshes"][0]["primitives"][0]["targets"]
    assert all(set(t) == {"POSITION", "NORMAL"} for t in targets)


def test_target_cap_warns_and_reports_the_real_error(grid, tmp_path):
    rng = np.random.default_rng(3)
    frames = grid.vertices + rng.normal(size=(8, grid.n_vertices, 3))  # full rank noise
    with pytest.warns(UserWarning, match="above tolerance"):
        report = write_glb(tmp_path / "capped.glb", grid, frames, 30.0, max_targets=3)
    assert report.n_targets == 3 and not report.tolerance_met
    rebuilt = read_glb(tmp_path / "capped.glb").frames
    np.testing.assert_allclose(np.linalg.norm(rebuilt - frames, axis=2).max(), report.max_error, rtol=1e-6)
    # the rank-2 truncated SVD is optimal: no rank-2 affine fit does better in the Frobenius norm
    centred = (frames - frames.mean(axis=0)).reshape(8, -1)
    best = np.sqrt((np.linalg.svd(centred, compute_uv=False)[2:] ** 2).sum())
    np.testing.assert_allclose(np.linalg.norm(rebuilt - frames), best, rtol=1e-4)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"path": "anim.gltf"}, "must end in .glb"),
        ({"frames": np.zeros((3, 5, 3))}, "expected shape"),
        ({"frames": np.full((2, 56, 3), np.nan)}, "NaN"),
        ({"frame_rate": 0.0}, "frame_rate"),
        ({"tolerance": -1.0}, "tolerance"),
        ({"max_targets": 0}, "max_targets"),
    ],
)
def test_bad_input_is_refused_and_nothing_is_written(grid, tmp_path, kwargs, match):
    args = {"path": "anim.glb", "frames": np.stack([grid.vertices] * 2), "frame_rate": 30.0, **kwargs}
    with pytest.raises(FaceDriveError, match=match):
        write_glb(tmp_path / args.pop("path"), grid, args.pop("frames"), args.pop("frame_rate"), **args)
    assert list(tmp_path.iterdir()) == []


def test_read_glb_refuses_other_files(tmp_path):
    (tmp_path / "x.glb").write_bytes(b"not a glb file at all")
    with pytest.raises(FaceDriveError, match="not a glTF binary"):
        read_glb(tmp_path / "x.glb")
    with pytest.raises(FaceDriveError, match="no such file"):
        read_glb(tmp_path / "missing.glb")


# ----------------------------------------------------------------------------- sequences


@pytest.mark.parametrize("suffix", [".obj", ".ply"])
def test_sequence_round_trips_every_frame(face_model, tmp_path, suffix):
    mesh = face_model.mesh()
    frames = _face_animation(face_model, n_frames=3)
    files = write_obj_sequence(tmp_path / "seq", mesh, frames, suffix=suffix)
    assert [f.name for f in files] == [f"frame_{i:05d}{suffix}" for i in range(3)]
    assert sorted(p.name for p in (tmp_path / "seq").iterdir()) == [f.name for f in files]
    for f, frame in zip(files, frames):
        back = load_mesh(f)
        np.testing.assert_allclose(back.vertices, frame, atol=1e-5)
        np.testing.assert_array_equal(back.faces, mesh.faces)  # quads stay quads
    if suffix == ".obj":
        back = load_mesh(files[0])
        np.testing.assert_array_equal(back.face_uv, mesh.face_uv)
        np.testing.assert_allclose(back.uv, mesh.uv, atol=1e-6)


def test_sequence_replaces_an_old_sequence_but_not_other_files(grid, tmp_path):
    frames = np.stack([grid.vertices + i for i in range(4)])
    write_obj_sequence(tmp_path / "seq", grid, frames)
    write_obj_sequence(tmp_path / "seq", grid, frames[:2])
    assert sorted(p.name for p in (tmp_path / "seq").iterdir()) == ["frame_00000.obj", "frame_00001.obj"]
    (tmp_path / "seq" / "notes.txt").write_text("keep me")
    with pytest.raises(FaceDriveError, match="other than frame files"):
        write_obj_sequence(tmp_path / "seq", grid, frames)
    assert (tmp_path / "seq" / "notes.txt").read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]  # no staging folders left


def test_sequence_failure_leaves_no_partial_folder(grid, tmp_path, monkeypatch):
    import facedrive.export.gltf as gltf

    calls = []

    def failing_save(path, mesh, vertices):
        calls.append(path)
        if len(calls) == 2:
            raise OSError("disk full")
        path.write_text("partial")

    monkeypatch.setattr(gltf, "save_mesh", failing_save)
    with pytest.raises(FaceDriveError, match=r"cannot write \(disk full\)"):  # named, not a raw OSError
        write_obj_sequence(tmp_path / "seq", grid, np.stack([grid.vertices] * 3), suffix=".ply")
    assert list(tmp_path.iterdir()) == []


def test_sequence_refuses_bad_input(grid, tmp_path):
    with pytest.raises(FaceDriveError, match="suffix"):
        write_obj_sequence(tmp_path / "seq", grid, np.stack([grid.vertices]), suffix=".stl")
    with pytest.raises(FaceDriveError, match="does not exist"):
        write_obj_sequence(tmp_path / "missing" / "seq", grid, np.stack([grid.vertices]))
    with pytest.raises(FaceDriveError, match="expected shape"):
        write_obj_sequence(tmp_path / "seq", grid, np.zeros((2, 3, 3)))


def test_point_cache_round_trip(grid, tmp_path):
    frames = np.stack([grid.vertices * (1 + 0.1 * i) for i in range(5)])
    write_point_cache(tmp_path / "cache.npz", grid, frames, 25.0)
    data = np.load(tmp_path / "cache.npz")
    assert data["vertices"].dtype == np.float32 and data["vertices"].shape == frames.shape
    np.testing.assert_allclose(data["vertices"], frames, atol=1e-6)
    np.testing.assert_array_equal(data["faces"], grid.faces)
    assert float(data["frame_rate"]) == 25.0
    with pytest.raises(FaceDriveError, match="must end in .npz"):
        write_point_cache(tmp_path / "cache.npy", grid, frames, 25.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache.npz"]
