"""Animated previews of a driven take: MP4 (through imageio-ffmpeg) and GIF, at the true speed.

Both are drawn headless as :mod:`facedrive.export.render` draws a still (orthographic, back
faces culled, painter's order, flat Lambert shading), but scan-converted by numpy
(:mod:`facedrive.export.raster`) one frame at a time instead of through matplotlib: a frame
is rendered, handed to the encoder and dropped, so memory does not grow with the take.

- MP4 holds every frame at the take's own frame rate (H.264, ``yuv420p`` so that every
  player opens it), so it lasts exactly ``F / frame_rate`` seconds.
- GIF stores delays in hundredths of a second, and browsers slow any delay under 2/100 s to
  1/10 s. The GIF shows every k-th frame, ``k`` the smallest stride with at most
  ``max_frames`` images (default 600) and delays of at least 2/100 s: a take of up to 600
  frames at up to 50 frames/s plays at its own rate, a longer one at ``frame_rate / k``
  (a 1,590-frame take at 30 frames/s: every 3rd frame, 10 images a second). Each image's
  delay is the rounded difference of the rounded start times, so rounding never accumulates
  and the whole GIF lasts ``F / frame_rate`` to the nearest 1/100 s. ``max_frames`` bounds
  the file: at the default 320 x 360 pixels an image of the ICT head took 32 kB
  (benchmarks/bench_previews.py), so a default GIF of a face stays near 20 MB at most.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FaceDriveError, positive_int, positive_number
from ..files import atomic_write
from .raster import preview_images
from .render import _animation

__all__ = ["PREVIEW_SUFFIXES", "preview_gif", "preview_mp4", "gif_delays", "DEFAULT_GIF_FRAMES"]

#: Preview formats: animated GIF and H.264 MP4.
PREVIEW_SUFFIXES = (".gif", ".mp4")
#: x264's speed preset for MP4 previews. Measured on 300 frames of the ICT head at 480 x 544, CRF 15 (quality 7):
#: "veryfast" encodes in 0.56x the CPU time of x264's default "medium", in a smaller file (0.37 against 0.42 MB),
#: at 44.5 dB PSNR against the rendered frames (medium: 45.3 dB); "ultrafast" saves little more CPU for a 4x file.
MP4_PRESET = "veryfast"
#: Most images in a GIF preview by default: 20 s at 30 frames/s, a longer take at a fraction of its rate.
DEFAULT_GIF_FRAMES = 600
_MIN_GIF_DELAY_CS = 2


def _checked_size(size) -> tuple[int, int]:
    width, height = (int(s) for s in size)
    if width < 16 or height < 16:
        raise FaceDriveError(f"size: expected at least 16 x 16 pixels, got {size!r}")
    return width, height


def gif_delays(n_frames: int, frame_rate: float, max_frames: int = DEFAULT_GIF_FRAMES) -> tuple[int, np.ndarray]:
    """The stride and per-image delays (hundredths of a second) of a GIF at the true speed.

    Parameters
    ----------
    n_frames : int
    frame_rate : float
    max_frames : int
        Most images.

    Returns
    -------
    stride : int
        Every ``stride``-th frame is shown.
    delays : (ceil(n_frames / stride),) int64
        Delay of each image; they add up to ``round(100 * n_frames / frame_rate)``.

    Examples
    --------
    >>> from facedrive.export.preview import gif_delays
    >>> stride, delays = gif_delays(300, 30.0)  # every frame, at the take's rate
    >>> int(stride), int(delays.sum()), sorted(set(delays.tolist()))
    (1, 1000, [3, 4])
    >>> stride, delays = gif_delays(1590, 30.0)  # a long take: every 3rd frame, 10 images a second
    >>> int(stride), int(delays.sum()), sorted(set(delays.tolist()))
    (3, 5300, [10])
    """
    n = positive_int(n_frames, "n_frames")
    rate = positive_number(frame_rate, "frame_rate")
    cap = positive_int(max_frames, "max_frames")
    stride = max(int(np.ceil(n / cap)), int(np.ceil(_MIN_GIF_DELAY_CS * rate / 100.0)))
    starts = np.append(np.arange(0, n, stride), n)
    return stride, np.diff(np.rint(100.0 * starts / rate).astype(np.int64))


def preview_gif(path, frames, faces, frame_rate: float, *, max_frames: int = DEFAULT_GIF_FRAMES, view="front",
                size: tuple[int, int] = (320, 360), loop: bool = True, progress=None) -> Path:
    """An animated GIF preview that lasts as long as the take.

    Parameters
    ----------
    path : str or Path
        Output file ending in ``.gif``; written atomically.
    frames : (F, N, 3) array
    faces : (F', K) int array
    frame_rate : float
        Frames per second of the animation.
    max_frames : int
        Most images in the GIF (see :func:`gif_delays`).
    view : str or (azimuth, elevation)
    size : (width, height)
        Image size in pixels.
    loop : bool
        Loop forever (otherwise play once).
    progress : callable, optional
        ``progress(label, done, total)`` while rendering.

    Returns
    -------
    Path

    Raises
    ------
    FaceDriveError
        On frames of the wrong shape, a bad frame rate, size or suffix.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export import preview_gif
    >>> mesh = fd.Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]))
    >>> frames = mesh.vertices + np.linspace(0, 0.5, 6)[:, None, None] * [1, 0, 0]
    >>> preview_gif("/tmp/tri.gif", frames, mesh.faces, 12.0, size=(32, 32)).name
    'tri.gif'
    """
    from PIL import Image

    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise FaceDriveError(f"{path}: a GIF preview must end in .gif")
    rate = positive_number(frame_rate, "frame_rate")
    positive_int(max_frames, "max_frames")
    size = _checked_size(size)
    mesh, frames = _animation(frames, faces)
    stride, delays = gif_delays(len(frames), rate, max_frames)
    # Pillow takes milliseconds and stores hundredths: multiples of 10 ms are exact
    durations = (10 * delays).tolist()

    def write(tmp: Path) -> None:  # images handed to Pillow one at a time (it keeps them palettised, 1 byte a pixel)
        images = (Image.fromarray(np.ascontiguousarray(image))
                  for image in preview_images(frames[::stride], mesh.triangles(), view, size, progress))
        first = next(images)
        first.save(tmp, format="GIF", save_all=True, append_images=images, duration=durations,
                   loop=0 if loop else 1)

    atomic_write(path, write)
    return path


def preview_mp4(path, frames, faces, frame_rate: float, *, view="front", size: tuple[int, int] = (480, 544),
                quality: int = 7, progress=None) -> Path:
    """An H.264 MP4 preview with every frame, at the take's frame rate and duration.

    Parameters
    ----------
    path : str or Path
        Output file ending in ``.mp4``; written atomically.
    frames : (F, N, 3) array
    faces : (F', K) int array
    frame_rate : float
        Frames per second: the video's rate.
    view : str or (azimuth, elevation)
    size : (width, height)
        Pixels; rounded up to even numbers (H.264 with 4:2:0 colour needs them).
    quality : int
        imageio-ffmpeg's 0-10 quality scale.
    progress : callable, optional
        ``progress(label, done, total)`` while rendering.

    Returns
    -------
    Path

    Raises
    ------
    FaceDriveError
        On frames of the wrong shape, a bad frame rate, size or suffix, or when the
        imageio-ffmpeg package is missing.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.export import preview_mp4
    >>> mesh = fd.Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]))
    >>> frames = mesh.vertices + np.linspace(0, 0.5, 6)[:, None, None] * [1, 0, 0]
    >>> preview_mp4("/tmp/tri.mp4", frames, mesh.faces, 12.0, size=(32, 32)).name
    'tri.mp4'
    """
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise FaceDriveError(f"{path}: an MP4 preview must end in .mp4")
    rate = positive_number(frame_rate, "frame_rate")
    width, height = _checked_size(size)
    width, height = width + width % 2, height + height % 2
    if not 0 <= int(quality) <= 10:
        raise FaceDriveError(f"quality: expected 0..10, got {quality!r}")
    try:
        import imageio_ffmpeg
    except ImportError:
        raise FaceDriveError("MP4 previews need the imageio-ffmpeg package: pip install imageio-ffmpeg") from None
    mesh, frames = _animation(frames, faces)
    triangles = mesh.triangles()

    def write(tmp: Path) -> None:  # each frame rendered, encoded (ffmpeg runs beside us) and dropped
        writer = imageio_ffmpeg.write_frames(str(tmp), (width, height), fps=rate, codec="libx264",
                                             pix_fmt_out="yuv420p", quality=int(quality), macro_block_size=2,
                                             output_params=["-preset", MP4_PRESET, "-f", "mp4"])
        writer.send(None)
        try:
            for image in preview_images(frames, triangles, view, (width, height), progress):
                writer.send(np.ascontiguousarray(image))
        finally:
            writer.close()

    atomic_write(path, write)
    return path
