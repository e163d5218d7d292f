"""Streaming frame writers and the streamed drive loop of animate (issue 10)."""

from __future__ import annotations

import tracemalloc
from dataclasses import replace

import numpy as np
import pytest

import facedrive as fd
from facedrive.animate import animate_take
from facedrive.export import read_point_cache, write_obj_sequence, write_point_cache
from facedrive.export.registry import open_frame_writer
from facedrive.export.stream import FrameFolderWriter, NpzFrameWriter, RawFrameWriter
from facedrive.motion import load_bundled_take


@pytest.fixture(scope="module")
def synthetic():
    return load_bundled_take()


@pytest.fixture(scope="module")
def target_mesh(synthetic, face_model):
    return face_model.mesh(synthetic.target_neutral(face_model))


def _frames(mesh, count, seed=0):
    rng = np.random.default_rng(seed)
    return (mesh.vertices[None] + rng.normal(scale=0.1, size=(count, mesh.n_vertices, 3))).astype(np.float32)


def test_streamed_npz_equals_the_point_cache_written_at_once(tmp_path, face_model):
    mesh = face_model.mesh()
    frames = _frames(mesh, 7)
    write_point_cache(tmp_path / "whole.npz", mesh, frames, 24.0)
    with NpzFrameWriter(tmp_path / "streamed.npz", mesh, 7, 24.0) as out:
        for chunk in (frames[:3], frames[3:4], frames[4:]):  # uneven chunks
            out.write(chunk)
    whole, streamed = np.load(tmp_path / "whole.npz"), np.load(tmp_path / "streamed.npz")
    assert sorted(whole.files) == sorted(streamed.files)
    for key in whole.files:
        np.testing.assert_array_equal(whole[key], streamed[key])
        assert whole[key].dtype == streamed[key].dtype


def test_raw_cache_holds_the_frames_exactly_and_maps_them(tmp_path):
    mesh = fd.Mesh(np.random.default_rng(1).normal(size=(7, 3)), np.array([[0, 1, 2, 3], [3, 4, 5, -1], [4, 5, 6, -1]]))
    frames = _frames(mesh, 5)
    with RawFrameWriter(tmp_path / "take.raw", mesh, 5, 59.94) as out:
        out.write(frames[:2])
        out.write(frames[2:])
    mapped, faces, rate = read_point_cache(tmp_path / "take.raw")
    assert isinstance(mapped, np.memmap) and not mapped.flags.writeable
    np.testing.assert_array_equal(mapped, frames)
    np.testing.assert_array_equal(faces, mesh.faces)
    assert rate == 59.94
    read, _, _ = read_point_cache(tmp_path / "take.raw", mmap=False)
    assert not isinstance(read, np.memmap) and np.array_equal(read, frames)
    # the documented layout, read without facedrive
    import json

    raw = (tmp_path / "take.raw").read_bytes()
    header = json.loads(raw[:4096])
    assert header["vertices"] == {"offset": 4096, "dtype": "<f4", "shape": [5, 7, 3]}
    start = header["faces"]["offset"]
    assert start % 64 == 0 and start >= 4096 + frames.nbytes
    np.testing.assert_array_equal(np.frombuffer(raw[4096:4096 + frames.nbytes], "<f4").reshape(5, 7, 3), frames)
    np.testing.assert_array_equal(np.frombuffer(raw[start:], "<i8").reshape(3, 4), mesh.faces)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "other-json"])
def test_a_damaged_raw_cache_is_refused_with_its_name(tmp_path, damage):
    mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    path = tmp_path / "take.raw"
    with RawFrameWriter(path, mesh, 4, 30.0) as out:
        out.write(np.zeros((4, 3, 3)))
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: 4096 + 20])
    elif damage == "garbage":
        path.write_bytes(b"\xff" * 100 + data[100:])
    else:
        path.write_bytes(b'{"format": "something else"}'.ljust(4096) + data[4096:])
    with pytest.raises(fd.FaceDriveError, match="take.raw"):
        read_point_cache(path)


def test_streamed_folder_equals_the_sequence_written_at_once(tmp_path, face_model):
    mesh = face_model.mesh()
    frames = _frames(mesh, 3)
    write_obj_sequence(tmp_path / "whole", mesh, frames)
    with FrameFolderWriter(tmp_path / "streamed", mesh, 3, 30.0) as out:
        out.write(frames[:2])
        out.write(frames[2])
    names = sorted(p.name for p in (tmp_path / "whole").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "streamed").iterdir())
    for name in names:
        assert (tmp_path / "whole" / name).read_text() == (tmp_path / "streamed" / name).read_text()


@pytest.mark.parametrize("name", ["take.npz", "take.raw", "frames"])
def test_an_incomplete_or_failed_stream_leaves_nothing(tmp_path, face_model, name):
    mesh = face_model.mesh()
    writer = open_frame_writer(tmp_path / name, mesh, 4, 30.0)
    writer.write(_frames(mesh, 2))
    with pytest.raises(fd.FaceDriveError, match="2 of 4 frames"):
        writer.close()
    with pytest.raises(RuntimeError), open_frame_writer(tmp_path / name, mesh, 4, 30.0) as out:
        out.write(_frames(mesh, 1))
        raise RuntimeError("the drive failed")
    assert list(tmp_path.iterdir()) == []  # no output, no temporary left behind


def test_a_stream_refuses_wrong_shapes_and_extra_frames(tmp_path, face_model):
    mesh = face_model.mesh()
    writer = open_frame_writer(tmp_path / "a.npz", mesh, 1, 30.0)
    with pytest.raises(fd.FaceDriveError, match="expected frames of shape"):
        writer.write(np.zeros((1, 5, 3)))
    with pytest.raises(fd.FaceDriveError, match="more frames than the 1 announced"):
        writer.write(_frames(mesh, 2))
    writer.abort()
    with pytest.raises(fd.FaceDriveError, match="cannot stream"):
        open_frame_writer(tmp_path / "a.glb", mesh, 1, 30.0)


def test_a_streamed_take_equals_the_take_held_in_memory(tmp_path, synthetic, target_mesh):
    take = synthetic.take.select(frames=slice(0, 40))
    positions = take.positions.copy()
    positions[[5, 6, 39]] = np.nan  # held frames, one at the end of the take
    take = replace(take, positions=positions)
    whole = animate_take(target_mesh, take, synthetic.marker_map, neutral_frames="0:5", repose_head=True)
    with open_frame_writer(tmp_path / "take.npz", target_mesh, take.n_frames, take.frame_rate) as out:
        streamed = animate_take(target_mesh, take, synthetic.marker_map, neutral_frames="0:5", repose_head=True,
                                batch_size=6, writer=out)  # chunks of 6: holds reach across chunk boundaries
    assert streamed.frames is None
    assert list(streamed.held_frames) == list(whole.held_frames) == [5, 6, 39]
    np.testing.assert_allclose(np.load(tmp_path / "take.npz")["vertices"], whole.frames, rtol=0, atol=1e-5)


def test_streaming_memory_does_not_grow_with_the_take(tmp_path, synthetic, target_mesh):
    def peak(n_frames):
        take = synthetic.take.select(frames=slice(0, n_frames))
        with open_frame_writer(tmp_path / f"t{n_frames}.npz", target_mesh, n_frames, take.frame_rate) as out:
            tracemalloc.start()
            animate_take(target_mesh, take, synthetic.marker_map, batch_size=20, writer=out)
            _, top = tracemalloc.get_traced_memory()
            tracemalloc.stop()
        return top

    short, long = peak(40), peak(240)
    frames_bytes = 200 * target_mesh.n_vertices * 3 * 4  # what holding the 200 extra frames would add
    assert long - short < 0.25 * frames_bytes


def test_a_take_too_large_for_memory_is_refused_unless_streamed(monkeypatch, synthetic, target_mesh):
    import facedrive.animate as animate

    monkeypatch.setattr(animate, "IN_MEMORY_LIMIT", 10 * target_mesh.n_vertices * 3 * 4)
    take = synthetic.take.select(frames=slice(0, 11))
    with pytest.raises(fd.FaceDriveError, match="stream it to OUT.npz"):
        animate_take(target_mesh, take, synthetic.marker_map)


def test_usd_stream_in_value_clips_equals_one_layer_and_interpolates_across_clips(tmp_path):
    pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core)")
    from pxr import Usd, UsdGeom

    from facedrive.export import read_usd
    from facedrive.export.usd import UsdFrameWriter

    rng = np.random.default_rng(3)
    mesh = fd.Mesh(rng.normal(size=(10, 3)), np.array([[0, 1, 2, 3], [3, 4, 5, -1]]))
    frames = rng.normal(size=(23, 10, 3)).astype(np.float32)
    for suffix in (".usdc", ".usda"):
        whole, clipped = tmp_path / f"whole{suffix}", tmp_path / f"clipped{suffix}"
        with UsdFrameWriter(whole, mesh, 23, 29.97) as out:
            out.write(frames)
        for attempt in range(2):  # a rewrite replaces the clips and removes the old ones
            with UsdFrameWriter(clipped, mesh, 23, 29.97, clip_bytes=5 * 10 * 12) as out:  # 5 frames a clip
                for chunk in np.array_split(frames * (attempt + 1), 4):
                    out.write(chunk)
        clips = sorted(tmp_path.glob(f"clipped{suffix}.clips-*"))
        assert len(clips) == 1 and len(list(clips[0].glob("clip_*.usdc"))) == 5  # 23 frames, 5 a clip
        for path, expected in ((whole, frames), (clipped, 2 * frames)):
            back, rate = read_usd(path)
            assert rate == 29.97
            np.testing.assert_array_equal(back, expected)
        stage = Usd.Stage.Open(str(clipped))
        points = UsdGeom.Mesh(stage.GetPrimAtPath("/facedrive/face")).GetPointsAttr()
        assert UsdGeom.Mesh(stage.GetPrimAtPath("/facedrive/face")).GetFaceVertexCountsAttr().Get() == [4, 3]
        for t in (4.5, 9.5, 2.25):  # across the clip boundaries 4|5 and 9|10, and inside a clip
            lo, w = int(t), t - int(t)
            np.testing.assert_allclose(np.asarray(points.Get(t)), 2 * ((1 - w) * frames[lo] + w * frames[lo + 1]),
                                       rtol=1e-6, atol=1e-6)


def test_a_failed_usd_stream_leaves_the_old_output_and_no_clips(tmp_path):
    pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core)")
    from facedrive.export import read_usd
    from facedrive.export.usd import UsdFrameWriter

    mesh = fd.Mesh(np.eye(3), np.array([[0, 1, 2]]))
    path = tmp_path / "take.usdc"
    with UsdFrameWriter(path, mesh, 8, 30.0, clip_bytes=2 * 36) as out:
        out.write(np.zeros((8, 3, 3)))
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(RuntimeError), UsdFrameWriter(path, mesh, 8, 30.0, clip_bytes=2 * 36) as out:
        out.write(np.ones((5, 3, 3)))
        raise RuntimeError("the drive failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert read_usd(path)[0].max() == 0.0
