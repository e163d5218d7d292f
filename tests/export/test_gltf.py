"""glTF export: valid files, morph targets that rebuild every frame, sequences and point caches."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.export import noise_scale, read_glb, write_glb, write_morph_glb
from facedrive.export.validate import gltf_validator_available, validate_glb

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


def _hard_face_take(model, n_frames: int = 48, seed: int = 5) -> np.ndarray:
    """:func:`_face_animation` with 0.01 cm vertex noise and a 0.3 cm bump on a few cheek vertices in
    one frame only: a take where a basis cut at the noise scale leaves a largest error above 0.1 cm."""
    frames = _face_animation(model, n_frames)
    rng = np.random.default_rng(seed)
    frames = frames + rng.normal(0.0, 0.01, frames.shape)
    cheek = np.argsort(np.linalg.norm(model.neutral - model.neutral[model.neutral[:, 0].argmax()], axis=1))[:5]
    frames[n_frames // 3, cheek, 2] += 0.3
    return frames


def _document(path) -> dict:
    data = path.read_bytes()
    return json.loads(data[20 : 20 + struct.unpack_from("<I", data, 12)[0]])


_PYGLTF_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5126: np.float32}
_PYGLTF_NORMALIZER = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}


def _rebuild_with_pygltflib(path):
    """Frames rebuilt by an independent reader, in mesh units: node(base + sum_k w_fk * target_k)."""
    pygltflib = pytest.importorskip("pygltflib")
    gltf = pygltflib.GLTF2().load(str(path))
    blob = gltf.binary_blob()

    def read(index, width):
        accessor = gltf.accessors[index]
        view = gltf.bufferViews[accessor.bufferView]
        dtype = np.dtype(_PYGLTF_DTYPES[accessor.componentType])
        stride = view.byteStride or dtype.itemsize * width
        start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
        raw = np.frombuffer(blob, np.uint8, stride * accessor.count, start).reshape(accessor.count, stride)
        values = raw[:, : dtype.itemsize * width].copy().view(dtype).astype(np.float64)
        if accessor.normalized:
            values = np.maximum(values / _PYGLTF_NORMALIZER[accessor.componentType], -1.0)
        return values

    primitive = gltf.meshes[0].primitives[0]
    base = read(primitive.attributes.POSITION, 3)
    targets = np.stack([read(t["POSITION"] if isinstance(t, dict) else t.POSITION, 3) for t in primitive.targets])
    sampler = gltf.animations[0].samplers[0]
    times = read(sampler.input, 1).ravel()
    weights = read(sampler.output, 1).reshape(len(times), len(targets))
    node = gltf.nodes[0]
    units = gltf.meshes[0].extras["facedrive"]["metersPerUnit"]
    scale = np.asarray(node.scale or [1.0, 1.0, 1.0]) / units
    translation = np.asarray(node.translation or [0.0, 0.0, 0.0]) / units
    frames = base[None] + np.tensordot(weights, targets, axes=1)
    return gltf, frames * scale + translation


@pytest.fixture(scope="module", params=["quantized", "float"])
def face_glb(request, tmp_path_factory, face_model):
    frames = _face_animation(face_model)
    path = tmp_path_factory.mktemp("glb") / f"face-{request.param}.glb"
    report = write_glb(path, face_model.mesh(), frames, 24.0, error_scale=0.005, meters_per_unit=0.01,
                       encoding=request.param)
    return path, report, frames


def test_face_animation_rebuilds_to_the_error_scale(face_glb):
    path, report, frames = face_glb
    assert report.error_scale == 0.005
    # the modes reach the scale; rounding to the file's precision adds a little
    assert report.rms_error <= 0.005 + (1e-3 if report.encoding == "quantized" else 1e-6)
    assert 2 <= report.n_targets < 12  # compressed, not one target per frame
    gltf, rebuilt = _rebuild_with_pygltflib(path)
    ours = read_glb(path)
    np.testing.assert_allclose(ours.frames, rebuilt, atol=1e-9)
    errors = np.linalg.norm(ours.file_frames - frames, axis=2)
    np.testing.assert_allclose(errors.max(), report.max_error, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(np.sqrt((errors**2).mean()), report.rms_error, rtol=1e-5)
    np.testing.assert_allclose(ours.times, np.arange(len(frames)) / 24.0, atol=1e-6)


def test_face_glb_layout_follows_the_spec(face_glb, face_model):
    path, report, frames = face_glb
    data = path.read_bytes()
    assert struct.unpack_from("<III", data) == (0x46546C67, 2, len(data))
    assert len(data) == report.file_bytes
    doc = _document(path)
    mesh_doc = doc["meshes"][0]
    primitive = mesh_doc["primitives"][0]
    accessors = doc["accessors"]
    k = len(primitive["targets"])
    assert k == report.n_targets == len(mesh_doc["extras"]["targetNames"]) == len(mesh_doc["weights"])
    for target in primitive["targets"]:
        assert "min" in accessors[target["POSITION"]] and "max" in accessors[target["POSITION"]]
    assert "min" in accessors[primitive["attributes"]["POSITION"]]
    sampler = doc["animations"][0]["samplers"][0]
    assert sampler["interpolation"] == "LINEAR"
    assert doc["animations"][0]["channels"][0]["target"] == {"node": 0, "path": "weights"}
    assert accessors[sampler["output"]]["count"] == len(frames) * k
    if report.encoding == "quantized":
        assert doc["extensionsRequired"] == ["KHR_mesh_quantization"]
        assert accessors[primitive["attributes"]["POSITION"]]["componentType"] == 5122
    else:
        assert "extensionsUsed" not in doc and doc["nodes"][0]["scale"] == [0.01, 0.01, 0.01]
    animation = read_glb(path)
    n = face_model.n_vertices
    # file order first, then one copy per extra UV of a seam vertex
    step = 0.5 * doc["nodes"][0]["scale"][0] / 0.01 / 32767 + 1e-6 if report.encoding == "quantized" else 1e-5
    np.testing.assert_allclose(animation.positions[:n], face_model.neutral, atol=step)
    np.testing.assert_allclose(animation.positions[n:], face_model.neutral[animation.seam_vertices], atol=step)
    assert animation.n_file_vertices == n == mesh_doc["extras"]["facedrive"]["fileVertices"]
    # every weight in the default shape-key slider range; the offset target held at 1
    assert animation.weights.min() >= 0.0 and animation.weights.max() <= 1.0
    assert animation.target_names[0] == "offset" and animation.target_names[1] == "motion_01"
    np.testing.assert_array_equal(animation.weights[:, 0], 1.0)


def test_uvs_are_carried_splitting_only_at_seams(face_glb, face_model):
    path, _, _ = face_glb
    animation = read_glb(path)
    mesh = face_model.mesh()
    from facedrive.mesh import triangulate

    corner_vertex, corner_uv = mesh.triangles().ravel(), triangulate(mesh.face_uv).ravel()
    n_pairs = len(np.unique(corner_vertex * len(mesh.uv) + corner_uv))
    assert len(animation.positions) == n_pairs  # one glTF vertex per (vertex, UV) pair: no more
    gltf_corner = animation.triangles.ravel()
    # the same triangles, corner for corner, once the copies are mapped back to file order
    file_of = np.concatenate([np.arange(mesh.n_vertices), animation.seam_vertices])
    np.testing.assert_array_equal(file_of[gltf_corner], corner_vertex)
    expected = mesh.uv[corner_uv] * [1.0, -1.0] + [0.0, 1.0]  # glTF's v points down
    np.testing.assert_allclose(animation.uv[gltf_corner], expected, atol=1e-6)


@needs_validator
def test_face_glb_passes_the_khronos_validator(face_glb):
    report = validate_glb(face_glb[0])
    issues = report["issues"]
    assert issues["numErrors"] == 0, issues["messages"]
    assert issues["numWarnings"] == 0, issues["messages"]
    assert report["info"]["hasMorphTargets"] and report["info"]["animationCount"] == 1
    assert report["info"]["maxUVs"] == 1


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
    broken = struct.pack("<III", 0x46546C67, 2, 20 + len(text) + len(binary))
    broken += struct.pack("<II", len(text), 0x4E4F534A)
    (tmp_path / "broken.glb").write_bytes(broken + text + binary)
    assert validate_glb(tmp_path / "broken.glb")["issues"]["numErrors"] > 0


def _smooth_modes_plus_noise(grid, n_modes=3, n_frames=240, noise=0.002, seed=4):
    rng = np.random.default_rng(seed)
    modes = rng.normal(size=(n_modes, grid.n_vertices, 3)) * 0.1
    t = np.linspace(0.0, 8.0, n_frames)
    curves = np.stack([np.sin((k + 1) * t + k) for k in range(n_modes)], axis=1)
    clean = grid.vertices + np.tensordot(curves, modes, axes=1)
    return clean, clean + rng.normal(0.0, noise, clean.shape)


def test_the_noise_scale_as_rms_bound_keeps_the_motion_and_drops_the_noise(grid, tmp_path):
    clean, noisy = _smooth_modes_plus_noise(grid)
    # the noise's own RMS vertex length is found from the data alone
    np.testing.assert_allclose(noise_scale(noisy), 0.002 * np.sqrt(3), rtol=0.15)
    report = write_glb(tmp_path / "denoised.glb", grid, noisy, 30.0, encoding="float",
                       error_scale=noise_scale(noisy), max_error=np.inf)
    assert report.n_targets == 1 + 3  # the offset and the three real modes, not the noise
    assert report.error_bound is None and report.error_scale == noise_scale(noisy)
    rebuilt = read_glb(tmp_path / "denoised.glb").file_frames
    rms = lambda a, b: np.sqrt(((a - b) ** 2).sum(axis=2).mean())  # noqa: E731
    assert rms(rebuilt, clean) < 0.5 * rms(noisy, clean)
    # asking for more modes keeps more of the noise
    more = write_glb(tmp_path / "more.glb", grid, noisy, 30.0, targets=20, encoding="float")
    assert more.n_targets == 21 and more.error_scale is None and more.rms_error < report.rms_error


def _smooth_modes_plus_a_rare_bump(grid, n_frames=120):
    """Three smooth modes over the whole take and a bump on two vertices in three frames only."""
    clean, _ = _smooth_modes_plus_noise(grid, n_frames=n_frames)
    frames = clean.copy()
    frames[40:43, [5, 6], 2] += 0.02  # a 2 % bump: tiny RMS, large at its vertices
    return frames


@pytest.mark.parametrize("encoding", ["quantized", "float"])
def test_the_default_count_bounds_the_largest_error_of_every_frame(grid, tmp_path, encoding):
    frames = _smooth_modes_plus_a_rare_bump(grid)
    bound = 0.002
    report = write_glb(tmp_path / "bounded.glb", grid, frames, 30.0, encoding=encoding, max_error=bound)
    errors = np.linalg.norm(read_glb(tmp_path / "bounded.glb").file_frames - frames, axis=2)
    assert report.error_bound == bound and errors.max() <= bound  # every vertex of every frame
    np.testing.assert_allclose(errors.max(), report.max_error, rtol=1e-5)
    assert report.n_targets > 1 + 3  # the bump needs its own mode: the RMS alone would drop it
    # the count is the smallest that meets the bound: one mode fewer does not
    fewer = write_glb(tmp_path / "fewer.glb", grid, frames, 30.0, encoding=encoding, targets=report.n_targets - 2)
    assert fewer.max_error > bound
    # the default bound is 1 mm in the mesh's units
    default = write_glb(tmp_path / "default.glb", grid, frames, 30.0, encoding=encoding, meters_per_unit=0.01)
    assert default.error_bound == pytest.approx(0.1) and default.max_error <= 0.1


def test_exact_rank_gives_offset_plus_one_target_per_mode(grid, tmp_path):
    rng = np.random.default_rng(1)
    modes = rng.normal(size=(2, grid.n_vertices, 3))
    curves = np.stack([np.sin(np.linspace(0, 3, 9)), np.linspace(-1, 2, 9) ** 2], axis=1)
    frames = grid.vertices + np.tensordot(curves, modes, axes=1)
    report = write_glb(tmp_path / "rank2.glb", grid, frames, 30.0, error_scale=1e-4, encoding="float")
    assert report.n_targets == 3
    assert report.max_error < 1e-5
    np.testing.assert_allclose(read_glb(tmp_path / "rank2.glb").frames, frames, atol=1e-5)


def test_a_still_pose_needs_only_the_offset_target(grid, tmp_path):
    pose = grid.vertices + [0.0, 0.0, 0.25]
    report = write_glb(tmp_path / "still.glb", grid, np.stack([pose] * 4), 30.0)
    assert report.n_targets == 1
    np.testing.assert_allclose(read_glb(tmp_path / "still.glb").frames, np.stack([pose] * 4), atol=1e-4)
    single = write_glb(tmp_path / "one.glb", grid, pose, 30.0)  # an (N, 3) array is one frame
    assert single.n_frames == 1 and single.n_targets == 1


def test_meshopt_compression_is_lossless_and_smaller(face_model, tmp_path):
    pytest.importorskip("meshopt", reason="the meshopt package is not installed (pip install meshopt)")
    frames = _face_animation(face_model, 40)
    quantized = write_glb(tmp_path / "q.glb", face_model.mesh(), frames, 24.0, meters_per_unit=0.01, targets=6)
    packed = write_glb(tmp_path / "m.glb", face_model.mesh(), frames, 24.0, meters_per_unit=0.01, targets=6,
                       encoding="meshopt")
    assert packed.file_bytes < 0.7 * quantized.file_bytes
    a, b = read_glb(tmp_path / "q.glb"), read_glb(tmp_path / "m.glb")
    np.testing.assert_array_equal(a.frames, b.frames)  # the vertex codec is lossless
    # the index codec may rotate a triangle's corners, never its winding
    same = np.zeros(len(a.triangles), dtype=bool)
    for r in range(3):
        same |= (np.roll(b.triangles, r, axis=1) == a.triangles).all(axis=1)
    assert same.all()
    doc = _document(tmp_path / "m.glb")
    assert doc["extensionsRequired"] == ["KHR_mesh_quantization", "EXT_meshopt_compression"]
    assert doc["buffers"][1]["extensions"]["EXT_meshopt_compression"]["fallback"] is True
    if gltf_validator_available():
        issues = validate_glb(tmp_path / "m.glb")["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


@needs_validator
@pytest.mark.parametrize("encoding", ["quantized", "float"])
def test_small_files_validate_too(grid, tmp_path, encoding):
    rng = np.random.default_rng(2)
    frames = grid.vertices + 0.05 * rng.normal(size=(5, grid.n_vertices, 3))
    for name, kwargs in {"plain.glb": {}, "no_normals.glb": {"morph_normals": False}, "one.glb": {}}.items():
        data = frames[:1] if name == "one.glb" else frames
        write_glb(tmp_path / name, grid, data, 10.0, encoding=encoding, targets=4 if name != "one.glb" else 0, **kwargs)
        issues = validate_glb(tmp_path / name)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, (name, issues["messages"])
    targets = _document(tmp_path / "no_normals.glb")["meshes"][0]["primitives"][0]["targets"]
    assert all(set(t) == {"POSITION"} for t in targets)
    targets = _document(tmp_path / "plain.glb")["meshes"][0]["primitives"][0]["targets"]
    assert all(set(t) == {"POSITION", "NORMAL"} for t in targets)


def test_target_cap_reports_the_real_error(grid, tmp_path):
    rng = np.random.default_rng(3)
    frames = grid.vertices + rng.normal(size=(8, grid.n_vertices, 3))  # full rank noise
    report = write_glb(tmp_path / "capped.glb", grid, frames, 30.0, max_targets=3, error_scale=1e-6, encoding="float")
    assert report.n_targets == 3
    rebuilt = read_glb(tmp_path / "capped.glb").frames
    np.testing.assert_allclose(np.linalg.norm(rebuilt - frames, axis=2).max(), report.max_error, rtol=1e-5)
    # the rank-2 truncated SVD is optimal: no rank-2 affine fit does better in the Frobenius norm
    centred = (frames - frames.mean(axis=0)).reshape(8, -1)
    best = np.sqrt((np.linalg.svd(centred, compute_uv=False)[2:] ** 2).sum())
    np.testing.assert_allclose(np.linalg.norm(rebuilt - frames), best, rtol=1e-4)


def test_same_input_same_bytes_and_rounding_noise_does_not_change_them(face_model, tmp_path):
    frames = _face_animation(face_model, 10)
    write_glb(tmp_path / "a.glb", face_model.mesh(), frames, 24.0, meters_per_unit=0.01)
    write_glb(tmp_path / "b.glb", face_model.mesh(), frames, 24.0, meters_per_unit=0.01)
    # what another thread count does to the driven frames: changes far below float32 precision
    wobble = 1e-12 * np.random.default_rng(0).normal(size=frames.shape)
    write_glb(tmp_path / "c.glb", face_model.mesh(), frames + wobble, 24.0, meters_per_unit=0.01)
    # a sign flip of every mode is undone by the sign rule
    assert (tmp_path / "a.glb").read_bytes() == (tmp_path / "b.glb").read_bytes() == (tmp_path / "c.glb").read_bytes()


def test_thread_count_does_not_change_the_bytes(face_model, tmp_path):
    import subprocess
    import sys

    np.save(tmp_path / "frames.npy", _face_animation(face_model, 16))
    script = (
        "import sys, numpy as np; from facedrive.datasets import load_face_model; "
        "from facedrive.export import write_glb; "
        f"write_glb(sys.argv[1], load_face_model().mesh(), np.load({str(tmp_path / 'frames.npy')!r}), 24.0)"
    )
    for threads in ("1", "2"):
        env = {**__import__("os").environ, "OMP_NUM_THREADS": threads, "OPENBLAS_NUM_THREADS": threads}
        subprocess.run([sys.executable, "-c", script, str(tmp_path / f"t{threads}.glb")], env=env, check=True)
    assert (tmp_path / "t1.glb").read_bytes() == (tmp_path / "t2.glb").read_bytes()


def test_named_targets_and_curves_round_trip(grid, tmp_path):
    rng = np.random.default_rng(5)
    shapes = rng.normal(size=(2, grid.n_vertices, 3)) * 0.1
    weights = rng.uniform(size=(6, 2))
    report = write_morph_glb(tmp_path / "rig.glb", grid, shapes, weights, 24.0, target_names=["jawOpen", "smile"],
                             encoding="float")
    animation = read_glb(tmp_path / "rig.glb")
    assert animation.target_names == ("jawOpen", "smile") and report.n_targets == 2
    np.testing.assert_allclose(animation.weights, weights, atol=1e-6)
    np.testing.assert_allclose(animation.targets[:, : grid.n_vertices], shapes, atol=1e-6)
    with pytest.raises(FaceDriveError, match="target_names"):
        write_morph_glb(tmp_path / "bad.glb", grid, shapes, weights, 24.0, target_names=["one"])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"path": "anim.gltf"}, "must end in .glb"),
        ({"frames": np.zeros((3, 5, 3))}, "expected shape"),
        ({"frames": np.full((2, 56, 3), np.nan)}, "NaN"),
        ({"frame_rate": 0.0}, "frame_rate"),
        ({"error_scale": -1.0}, "error_scale"),
        ({"max_targets": 0}, "max_targets"),
        ({"max_targets": True}, "max_targets"),
        ({"targets": 2.0}, "targets"),
        ({"targets": 200}, "exceed max_targets"),
        ({"max_error": 0.0}, "max_error"),
        ({"encoding": "draco"}, "encoding"),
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
