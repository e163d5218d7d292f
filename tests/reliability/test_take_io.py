"""Takes written and read back exactly, at any scale and with holes (hypothesis-fuzzed).

TRC, CSV and NPZ keep float64 bit for bit; C3D stores float32, so it keeps the float32
value. Missing samples stay missing, and nothing else becomes missing.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from facedrive.motion import Take, read_take, write_take

FUZZ = settings(max_examples=60, derandomize=True, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@st.composite
def takes(draw):
    n_frames, n_markers = draw(st.integers(2, 6)), draw(st.integers(1, 4))
    values = draw(st.lists(st.floats(-1e4, 1e4, allow_nan=False, width=64), min_size=n_frames * n_markers * 3,
                           max_size=n_frames * n_markers * 3))
    scale = 10.0 ** draw(st.integers(-30, 30))
    positions = np.array(values).reshape(n_frames, n_markers, 3) * scale
    holes = np.array(draw(st.lists(st.booleans(), min_size=n_frames * n_markers, max_size=n_frames * n_markers)))
    holes = holes.reshape(n_frames, n_markers)
    holes[0] = False  # keep the take non-empty
    positions[holes] = np.nan
    rate = draw(st.sampled_from([24.0, 25.0, 30.0, 59.94, 100.0, 120.0]))
    return Take(positions, [f"m{j}" for j in range(n_markers)], frame_rate=rate, units="mm")


@FUZZ
@given(take=takes(), suffix=st.sampled_from([".trc", ".csv", ".npz", ".c3d"]))
def test_fuzzed_takes_round_trip(tmp_path, take, suffix):
    path = tmp_path / f"take{suffix}"
    write_take(path, take)
    back = read_take(path, units="mm")
    expected = take.positions.astype(np.float32).astype(np.float64) if suffix == ".c3d" else take.positions
    np.testing.assert_array_equal(np.isnan(back.positions), np.isnan(expected))
    np.testing.assert_array_equal(back.positions, expected)
    assert back.marker_names == take.marker_names
    assert abs(back.frame_rate - take.frame_rate) <= 1e-6 * take.frame_rate
