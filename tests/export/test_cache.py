"""Sequences and the NPZ point cache: every frame kept exactly, nothing half-written."""

from __future__ import annotations

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.export import read_point_cache, write_obj_sequence, write_point_cache
from facedrive.mesh import load_mesh
from tests.export.test_gltf import _face_animation


@pytest.mark.parametrize("suffix", [".obj", ".ply"])
def test_sequence_round_trips_every_frame(face_model, tmp_path, suffix):
    mesh = face_model.mesh()
    frames = _face_animation(face_model, n_frames=3)
    files = write_obj_sequence(tmp_path / "seq", mesh, frames, suffix=suffix)
    assert [f.name for f in files] == [f"frame_{i:05d}{suffix}" for i in range(3)]
    assert sorted(p.name for p in (tmp_path / "seq").iterdir()) == [f.name for f in files]
    for f, frame in zip(files, frames, strict=True):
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
    import facedrive.export.stream as cache  # the sequence writer is the frame-folder stream writer

    calls = []

    def failing_save(path, mesh, vertices):
        calls.append(path)
        if len(calls) == 2:
            raise OSError("disk full")
        path.write_text("partial")

    monkeypatch.setattr(cache, "save_mesh", failing_save)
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
    data.close()
    read_frames, read_faces, rate = read_point_cache(tmp_path / "cache.npz")
    np.testing.assert_allclose(read_frames, frames, atol=1e-6)
    assert rate == 25.0 and read_faces.shape == grid.faces.shape
    with pytest.raises(FaceDriveError, match="must end in .npz"):
        write_point_cache(tmp_path / "cache.npy", grid, frames, 25.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache.npz"]
