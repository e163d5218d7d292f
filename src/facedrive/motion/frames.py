"""Frame ranges of a take, as the command line writes them (``"A:B"`` or ``"A"``)."""

from __future__ import annotations

from ..errors import FaceDriveError, quoted

__all__ = ["parse_frame_range"]


def parse_frame_range(text, n_frames: int, *, name: str = "--neutral-frames") -> slice:
    """Parse ``"A:B"`` (frames A..B-1) or ``"A"`` (one frame) into a slice within the take.

    Parameters
    ----------
    text : str or slice
    n_frames : int
        Frames of the take.
    name : str
        What to call it in a message.

    Returns
    -------
    slice
        With ``0 <= start < stop <= n_frames``.

    Examples
    --------
    >>> parse_frame_range("10:20", 100), parse_frame_range("5", 100), parse_frame_range(":30", 100)
    (slice(10, 20, None), slice(5, 6, None), slice(0, 30, None))
    """
    if isinstance(text, slice):
        s = text
    else:
        try:
            parts = [p.strip() for p in str(text).split(":")]
            if len(parts) == 1:
                a = int(parts[0])
                s = slice(a, a + 1)
            elif len(parts) == 2:
                s = slice(int(parts[0]) if parts[0] else 0, int(parts[1]) if parts[1] else n_frames)
            else:
                raise ValueError
        except ValueError:
            raise FaceDriveError(f"{name}: expected A:B or A (frame indices), got {quoted(text)}") from None
    start, stop, _ = s.indices(n_frames)
    if stop <= start:
        raise FaceDriveError(f"{name}: the range {quoted(text)} holds no frame of the take's {n_frames}")
    return slice(start, stop)
