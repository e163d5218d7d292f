"""Frame ranges as the command line writes them."""

from __future__ import annotations

import pytest

from facedrive.errors import FaceDriveError
from facedrive.motion.frames import parse_frame_range


@pytest.mark.parametrize("text, expected", [("10:20", slice(10, 20)), ("5", slice(5, 6)), (":30", slice(0, 30)),
                                            ("90:", slice(90, 100)), ("0:500", slice(0, 100))])
def test_ranges_are_slices_within_the_take(text, expected):
    assert parse_frame_range(text, 100) == expected


@pytest.mark.parametrize("text, message", [("banana", "expected A:B or A"), ("1:2:3", "expected A:B or A"),
                                           ("20:10", "holds no frame"), ("150:160", "holds no frame")])
def test_a_bad_range_is_named_with_the_option(text, message):
    with pytest.raises(FaceDriveError, match=f"--neutral-frames: .*{message}"):
        parse_frame_range(text, 100)


def test_a_hostile_range_is_quoted_short_on_one_line():
    """A huge or multi-line argument is cut and escaped in the message, not echoed whole."""
    with pytest.raises(FaceDriveError) as err:
        parse_frame_range("x" * 100_000 + "\n:" + "y" * 10, 100)
    message = str(err.value)
    assert len(message) < 200 and "\n" not in message
