"""Animated previews: MP4 with every frame at the true rate, GIF at the true duration."""

from __future__ import annotations

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.export.preview import DEFAULT_GIF_FRAMES, gif_delays, preview_gif, preview_mp4


def _moving(grid, n):
    # motion in the image plane: GIF writers merge identical consecutive images
    return np.stack([grid.vertices + [0, 0.05 * i, 0] for i in range(n)])


def _gif_durations(path):
    from PIL import Image

    durations = []
    with Image.open(path) as image:
        for index in range(image.n_frames):
            image.seek(index)
            durations.append(image.info["duration"])
    return durations


def test_gif_lasts_as_long_as_the_take(grid, tmp_path):
    frames = _moving(grid, 7)
    preview_gif(tmp_path / "anim.gif", frames, grid.faces, 10.0, max_frames=3, size=(96, 80))
    import imageio.v3 as iio

    images = iio.imread(tmp_path / "anim.gif", index=None)
    assert images.shape[:3] == (3, 80, 96)  # frames 0, 3 and 6
    assert not np.array_equal(images[0], images[-1])
    # frames 0-2, 3-5 and 6: 300, 300 and 100 ms, 0.7 s in all like the take
    assert _gif_durations(tmp_path / "anim.gif") == [300, 300, 100]


@pytest.mark.parametrize("n_frames, rate", [(300, 30.0), (300, 29.97), (241, 24.0), (500, 120.0), (10, 60.0),
                                            (1590, 30.0), (5000, 24.0)])
@pytest.mark.parametrize("max_frames", [60, DEFAULT_GIF_FRAMES])
def test_gif_delays_add_up_to_the_true_duration_and_never_get_clamped(n_frames, rate, max_frames):
    stride, delays = gif_delays(n_frames, rate, max_frames)
    assert delays.sum() == round(100 * n_frames / rate)
    assert delays.min() >= 2  # browsers slow delays below 2/100 s to 1/10 s
    assert len(delays) == -(-n_frames // stride) <= max_frames
    # the smallest such stride: one less would need more images or a delay under 2/100 s
    assert stride == 1 or -(-n_frames // (stride - 1)) > max_frames or 100 * (stride - 1) / rate < 2
    # every image starts at its frame's true time to within the 1/100 s rounding: no drift
    starts = np.concatenate([[0], np.cumsum(delays)[:-1]])
    assert np.abs(starts - 100 * stride * np.arange(len(delays)) / rate).max() <= 0.5 + 1e-9


def test_mp4_has_every_frame_at_the_true_rate(grid, tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="imageio-ffmpeg is not installed")
    frames = _moving(grid, 12)
    preview_mp4(tmp_path / "anim.mp4", frames, grid.faces, 24.0, size=(63, 48))
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "anim.mp4"))
    meta = next(reader)
    decoded = [np.frombuffer(f, np.uint8).reshape(meta["size"][1], meta["size"][0], 3) for f in reader]
    assert meta["fps"] == 24.0 and meta["size"] == (64, 48)  # width rounded up to even
    assert len(decoded) == 12
    assert meta["duration"] == pytest.approx(0.5, abs=1e-3)
    assert not np.array_equal(decoded[0], decoded[-1])


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda g, p: preview_gif(p / "x.png", _moving(g, 2), g.faces, 10), "must end in .gif"),
        (lambda g, p: preview_gif(p / "x.gif", _moving(g, 2), g.faces, 0), "frame_rate"),
        (lambda g, p: preview_gif(p / "x.gif", _moving(g, 2), g.faces, 10, max_frames=True), "max_frames"),
        (lambda g, p: preview_mp4(p / "x.gif", _moving(g, 2), g.faces, 10), "must end in .mp4"),
        (lambda g, p: preview_mp4(p / "x.mp4", _moving(g, 2), g.faces, -1), "frame_rate"),
        (lambda g, p: preview_mp4(p / "x.mp4", _moving(g, 2), g.faces, 10, size=(8, 8)), "size"),
    ],
)
def test_bad_input_is_refused(grid, tmp_path, call, match):
    with pytest.raises(FaceDriveError, match=match):
        call(grid, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_a_take_within_the_gif_bound_plays_every_frame_at_its_rate(grid, tmp_path):
    frames = _moving(grid, 9)
    preview_gif(tmp_path / "all.gif", frames, grid.faces, 25.0, size=(48, 40))
    assert _gif_durations(tmp_path / "all.gif") == [40] * 9  # 25 frames/s: 4/100 s each, every frame


def test_mp4_frames_are_the_rasterised_images(grid, tmp_path):
    # what the encoder received is what preview_images drew (up to H.264's loss on flat colours)
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="imageio-ffmpeg is not installed")
    from facedrive.export.raster import preview_images

    frames = _moving(grid, 4)
    preview_mp4(tmp_path / "anim.mp4", frames, grid.faces, 10.0, size=(64, 48), quality=10)
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "anim.mp4"))
    assert next(reader)["size"] == (64, 48)
    decoded = [np.frombuffer(f, np.uint8).reshape(48, 64, 3) for f in reader]
    drawn = list(preview_images(frames, grid.triangles(), "front", (64, 48)))
    for got, want in zip(decoded, drawn, strict=True):
        assert np.median(np.abs(got.astype(int) - want)) <= 2
