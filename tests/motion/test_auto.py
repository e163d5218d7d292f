"""Automatic stable markers, neutral frames and regions."""

from __future__ import annotations

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.motion import Take
from facedrive.motion.auto import choose_neutral_frames, choose_stable_markers, marker_regions


def _take(seed=0):
    rng = np.random.default_rng(seed)
    head = rng.normal(size=(6, 3)) * 50
    frames = np.repeat(head[None], 60, axis=0) + rng.normal(size=(60, 6, 3)) * 0.01
    moving = head[:2] + rng.normal(size=(60, 2, 3)) * 4
    names = ["forehead_l", "a", "b", "c", "d", "e", "jaw", "x"]
    return Take(np.concatenate([frames, moving], axis=1), names, 30.0)


def test_stable_markers_are_the_rigid_ones_never_jaw():
    choice = choose_stable_markers(_take(), count=6)
    assert sorted(choice.names) == ["a", "b", "c", "d", "e", "forehead_l"]
    assert choice.residual < 0.1
    with pytest.raises(FaceDriveError, match="at least 4"):
        choose_stable_markers(_take().select(markers=["a", "b", "jaw", "x"]))


def test_neutral_frames_find_the_rest_window():
    rest = np.zeros((1, 4, 3))
    take = np.concatenate([rest + 3.0] * 30 + [rest] * 60 + [rest - 3.0] * 20 + [rest] * 30)
    choice = choose_neutral_frames(take, frame_rate=60.0)
    assert choice.distance == pytest.approx(0.0) and choice.frames.stop - choice.frames.start == 15
    assert 30 <= choice.frames.start < 90 or choice.frames.start >= 110
    with pytest.raises(FaceDriveError, match="no frame"):
        choose_neutral_frames(np.full((5, 4, 3), np.nan), frame_rate=30.0)


def test_regions_cover_every_marker_once():
    rng = np.random.default_rng(0)
    neutral = rng.normal(size=(20, 3))
    names = [f"m{i}" for i in range(20)]
    regions = marker_regions(neutral, names, n_regions=4)
    members = sorted(n for r in regions.values() for n in r)
    assert members == sorted(names) and all(len(r) >= 2 for r in regions.values())
    with pytest.raises(FaceDriveError, match="n_regions"):
        marker_regions(neutral[:5], names[:5], n_regions=4)
