"""The output-writer registry: one writer per kind, whole takes through the stream writers, the GLB's cap named."""

from __future__ import annotations

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.export import read_point_cache
from facedrive.export.registry import FOLDER, OUTPUT_WRITERS, open_frame_writer, output_writer, write_animation


def test_every_kind_has_one_writer_and_unknown_suffixes_are_refused(tmp_path):
    assert set(OUTPUT_WRITERS) == {".glb", ".fbx", ".usdc", ".usda", ".npz", ".raw", ".csv", FOLDER}
    assert all((w.stream is None) != (w.whole is None) for w in OUTPUT_WRITERS.values())
    assert output_writer(tmp_path / "a.NPZ").key == ".npz" and output_writer(tmp_path / "frames").key == FOLDER
    with pytest.raises(FaceDriveError, match="unknown output '.abc'"):
        output_writer(tmp_path / "a.abc")
    with pytest.raises(FaceDriveError, match="cannot stream frames to '.glb'"):
        open_frame_writer(tmp_path / "a.glb", None, 1, 30.0)


@pytest.mark.parametrize("name", ["a.npz", "a.raw", "frames"])
def test_a_whole_take_is_its_stream_writer_fed_once(grid, tmp_path, name):
    frames = np.stack([grid.vertices + 0.1 * i for i in range(4)])
    lines = write_animation(tmp_path / name, grid, frames, 24.0, units="cm")
    assert " MB in " in lines[0] and lines[0].endswith("s (every frame exact)")
    if name == "frames":
        assert sorted(p.name for p in (tmp_path / name).iterdir())[0] == "frame_00000.obj"
    else:
        back, faces, rate = read_point_cache(tmp_path / name)
        np.testing.assert_allclose(back, frames, atol=1e-6)
        assert rate == 24.0


def test_the_glb_line_says_when_it_stopped_at_the_cap(grid, tmp_path):
    rng = np.random.default_rng(0)
    frames = grid.vertices + rng.standard_normal((40, grid.n_vertices, 3))  # full rank: no small count suffices
    [line] = write_animation(tmp_path / "a.glb", grid, frames, 24.0, units="mm", glb_max_targets=3,
                             glb_error_scale=1e-6)
    assert "3 morph targets (stopped at the cap of 3 targets" in line and " mm" in line
    [line] = write_animation(tmp_path / "b.glb", grid, frames[:1].repeat(5, axis=0), 24.0, units="cm")
    assert "stopped at the cap" not in line and "cm" in line
