"""C3D takes longer than 65,535 frames: written so that they read back whole, never silently cut.

The C3D header numbers frames with 16-bit words and POINT:FRAMES is a 16-bit integer, so
neither can count past 65,535. The standard's way out, which Vicon and ezc3d use, is
POINT:LONG_FRAMES (a float) and TRIAL:ACTUAL_START_FIELD / ACTUAL_END_FIELD (two 16-bit
words each). A long take must come back with every frame, or be refused by file name.
"""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.motion import Take, read_take, write_c3d

from tests.reliability.conftest import assert_refused, run_cli

#: Past the 16-bit frame count by more than one data block; two markers keep the file small (2 MB).
LONG = 65_535 + 4_000


def _long_take(n_frames: int = LONG) -> Take:
    rng = np.random.default_rng(17)
    positions = rng.normal(scale=50.0, size=(n_frames, 2, 3))
    positions[rng.random((n_frames, 2)) < 0.01] = np.nan  # occlusions everywhere, past 65,535 too
    positions[-3:, 1] = np.nan  # a gap at the very end: the end must not be read as cut
    return Take(positions, ["lip", "jaw"], frame_rate=240.0, units="mm")


@pytest.fixture(scope="module")
def long_c3d(tmp_path_factory):
    take = _long_take()
    path = tmp_path_factory.mktemp("long") / "long.c3d"
    write_c3d(path, take)
    return path, take


def test_a_take_past_65535_frames_round_trips_whole(long_c3d):
    path, take = long_c3d
    back = read_take(path)
    assert back.n_frames == take.n_frames
    assert back.marker_names == take.marker_names and back.frame_rate == take.frame_rate
    np.testing.assert_array_equal(back.present, take.present)
    np.testing.assert_array_equal(back.positions[back.present], take.positions.astype(np.float32)[take.present])


def test_a_long_take_states_its_length_as_the_standard_allows(long_c3d):
    import ezc3d

    path, take = long_c3d
    parameters = ezc3d.c3d(str(path))["parameters"]
    assert parameters["POINT"]["LONG_FRAMES"]["value"][0] == take.n_frames
    start, end = (parameters["TRIAL"][name] for name in ("ACTUAL_START_FIELD", "ACTUAL_END_FIELD"))
    assert start["type"] == end["type"] == 2  # INT words, as Vicon writes them

    def frame_number(words):
        low, high = (int(w) % 65536 for w in words)
        return low + 65536 * high

    assert frame_number(start["value"]) == 1 and frame_number(end["value"]) == take.n_frames


def test_a_take_of_exactly_65535_frames_needs_no_long_count(tmp_path):
    import ezc3d

    take = _long_take(65_535)
    path = tmp_path / "full.c3d"
    write_c3d(path, take)
    assert "LONG_FRAMES" not in ezc3d.c3d(str(path))["parameters"]["POINT"]
    assert read_take(path).n_frames == 65_535


def _without_long_count(path, tmp_path):
    """The same bytes with the long-take parameters renamed away: a file from a writer that stops at 16 bits."""
    data = path.read_bytes()
    for name in (b"LONG_FRAMES", b"ACTUAL_END_FIELD", b"ACTUAL_START_FIELD"):
        assert data.count(name) == 1
        data = data.replace(name, b"X" * len(name))
    out = tmp_path / "unstated.c3d"
    out.write_bytes(data)
    return out


def test_data_past_a_full_16_bit_count_with_no_long_count_is_refused_by_name(long_c3d, tmp_path, capsys,
                                                                             animate_case):
    unstated = _without_long_count(long_c3d[0], tmp_path)
    with pytest.raises(fd.FaceDriveError, match="LONG_FRAMES") as info:
        read_take(unstated)
    assert str(info.value).startswith(str(unstated))
    code, _, err = run_cli(capsys, "animate", animate_case["mesh_path"], unstated, "--map", animate_case["map"],
                           "-o", tmp_path / "out.npz")
    assert_refused(code, err, unstated)


def test_a_cut_long_take_is_refused_as_truncated(long_c3d, tmp_path):
    path = tmp_path / "cut.c3d"
    data = long_c3d[0].read_bytes()
    path.write_bytes(data[: len(data) - 20_000])
    with pytest.raises(fd.FaceDriveError, match=rf"truncated C3D file .*ACTUAL_END_FIELD promises {LONG} frames"):
        read_take(path)


def test_long_counts_that_disagree_are_refused(long_c3d, tmp_path):
    data = bytearray(long_c3d[0].read_bytes())
    record = data.index(b"LONG_FRAMES") + len(b"LONG_FRAMES") + 2  # past the name and the offset word
    at = record + 2 + data[record + 1]  # past the type byte, the dimension count and the dimensions
    stated = np.frombuffer(bytes(data[at:at + 4]), "<f4")[0]
    assert stated == LONG
    data[at:at + 4] = np.float32(LONG + 10).tobytes()
    path = tmp_path / "disagree.c3d"
    path.write_bytes(bytes(data))
    with pytest.raises(fd.FaceDriveError, match="ACTUAL_END_FIELD give .* but POINT:LONG_FRAMES"):
        read_take(path)
