"""Gap reports: where the markers of a take are missing, and for how long.

A *gap report* lists the runs of frames in which a marker is missing for longer than a
tolerance, and the frames in which every marker is missing: the driver can solve a frame
with the markers it has, but long gaps and empty frames are worth knowing about before a
take is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import FaceDriveError, non_negative_int
from .io import Take

__all__ = ["Gap", "GapReport", "gap_report"]


@dataclass(frozen=True)
class Gap:
    """A run of frames ``start, ..., start + length - 1`` in which ``marker`` is missing."""

    marker: str
    start: int
    length: int


@dataclass(frozen=True)
class GapReport:
    """Gaps longer than ``max_gap_frames`` and the frames with no marker at all.

    Attributes
    ----------
    gaps : list of Gap
        Ordered by marker (take order), then start frame.
    empty_frames : (E,) int64
        Frames in which every marker is missing.
    missing_fraction : (m,) float64
        Fraction of frames in which each marker is missing.
    marker_names : list of str
    max_gap_frames : int
    n_frames : int
    """

    gaps: list[Gap]
    empty_frames: np.ndarray
    missing_fraction: np.ndarray
    marker_names: list[str]
    max_gap_frames: int
    n_frames: int

    @property
    def ok(self) -> bool:
        """True when there is no gap longer than allowed and no empty frame."""
        return not self.gaps and len(self.empty_frames) == 0

    def __str__(self) -> str:
        lines = [
            f"{len(self.gaps)} gaps longer than {self.max_gap_frames} frames in {self.n_frames} frames; "
            f"{len(self.empty_frames)} frames with no marker; "
            f"{100 * float(self.missing_fraction.mean()):.2f}% of samples missing"
        ]
        if len(self.empty_frames):
            starts, lengths = _runs(np.isin(np.arange(self.n_frames), self.empty_frames)[:, None])[1:]
            more = len(starts) - _LISTED_GAPS
            lines.append("  empty frames: " + ", ".join(
                f"{s}" if n == 1 else f"{s}-{s + n - 1}"
                for s, n in zip(starts[:_LISTED_GAPS], lengths[:_LISTED_GAPS], strict=True))
                + (f" and {more} more runs" if more > 0 else ""))
        for gap in self.gaps[:_LISTED_GAPS]:  # a long take has thousands: they are all in .gaps
            lines.append(f"  {gap.marker}: frames {gap.start}-{gap.start + gap.length - 1} ({gap.length})")
        if len(self.gaps) > _LISTED_GAPS:
            lines.append(f"  ... and {len(self.gaps) - _LISTED_GAPS} more gaps")
        return "\n".join(lines)


#: Gaps a report lists in its text (all of them stay in ``GapReport.gaps``).
_LISTED_GAPS = 20

#: Bytes of (frames x markers) masks gap_report holds at once.
_MASK_BYTES = 1 << 20


def _runs(missing: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of True down each column of an (F, m) mask: (column, start, length), column-major."""
    padded = np.zeros((missing.shape[0] + 2, missing.shape[1]), dtype=np.int8)
    padded[1:-1] = missing
    step = np.diff(padded, axis=0).T  # (m, F + 1)
    column, start = np.nonzero(step == 1)
    _, end = np.nonzero(step == -1)  # same order: runs alternate start/end within a column
    return column, start, end - start


def gap_report(take: Take, max_gap_frames: int = 0, *, markers=None) -> GapReport:
    """List the runs of missing samples longer than ``max_gap_frames``, and the empty frames.

    Parameters
    ----------
    take : Take
    max_gap_frames : int
        Longest tolerated run of missing frames per marker (0 reports every gap).
    markers : sequence of str, optional
        Report on these markers only (default: all), as ``take.select(markers=...)`` would,
        without its copy of the positions.

    Returns
    -------
    GapReport

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.motion import Take, gap_report
    >>> positions = np.zeros((10, 2, 3)); positions[3:7, 1] = np.nan
    >>> report = gap_report(Take(positions, ["a", "b"], frame_rate=30.0), max_gap_frames=2)
    >>> report.gaps
    [Gap(marker='b', start=3, length=4)]
    """
    if not isinstance(take, Take):
        raise FaceDriveError(f"take: expected a facedrive.motion.Take, got {type(take).__name__}")
    max_gap_frames = non_negative_int(max_gap_frames, "max_gap_frames")
    columns = np.arange(take.n_markers) if markers is None else take.marker_index(markers)
    names = [take.marker_names[c] for c in columns]
    n_frames = take.n_frames
    # a few markers' (F, k) masks at a time: the whole take's would be several bytes per sample beside it
    group = max(1, _MASK_BYTES // max(n_frames, 1))
    gaps, empty, fraction = [], np.ones(n_frames, dtype=bool), np.empty(len(columns))
    for first in range(0, len(columns), group):  # a loop over groups of markers, never over frames
        missing = np.isnan(take.positions[:, columns[first:first + group], 0])
        column, start, length = _runs(missing)
        keep = length > max_gap_frames
        gaps += [Gap(names[first + c], int(s), int(n))
                 for c, s, n in zip(column[keep], start[keep], length[keep], strict=True)]
        empty &= missing.all(axis=1)
        fraction[first:first + group] = missing.mean(axis=0)
    return GapReport(
        gaps=gaps,
        empty_frames=np.flatnonzero(empty),
        missing_fraction=fraction,
        marker_names=names,
        max_gap_frames=int(max_gap_frames),
        n_frames=n_frames,
    )
