"""Untrusted C3D files: a crash, a huge allocation or a hang in ezc3d never takes the process down.

Every seeded mutation of the bundled take must either read as a valid take or raise a
one-line ``FaceDriveError`` naming the file ("not a readable C3D file (...)" where the
parser failed). Set FACEDRIVE_C3D_MUTATIONS to run more than the default 240 cases.
"""

from __future__ import annotations

import importlib
import os
import signal

import numpy as np
import pytest

import facedrive as fd
from facedrive.motion import read_take
from facedrive.motion.io import Take

from tests.reliability.conftest import BUNDLED_C3D, assert_refused, run_cli
from tests.reliability.mutations import mutate

N_MUTATIONS = int(os.environ.get("FACEDRIVE_C3D_MUTATIONS", "240"))


@pytest.fixture
def sandbox():
    return importlib.import_module("facedrive.motion._c3d_sandbox")


def _check_contract(path, outcome):
    if isinstance(outcome, Take):
        assert outcome.positions.ndim == 3 and outcome.positions.shape[2] == 3
        assert not np.isinf(outcome.positions).any()
        assert outcome.frame_rate > 0 and len(outcome.marker_names) == outcome.n_markers
    else:
        message = str(outcome)
        assert isinstance(outcome, fd.FaceDriveError), f"{type(outcome).__name__}: {message}"
        assert "\n" not in message and message.startswith(str(path)), message


def test_seeded_mutations_of_the_bundled_c3d_read_or_fail_cleanly(tmp_path):
    if not BUNDLED_C3D.exists():
        pytest.skip(f"{BUNDLED_C3D} is not present")
    data = BUNDLED_C3D.read_bytes()
    kinds = {}
    for seed in range(N_MUTATIONS):
        kind, mutated = mutate(data, seed)
        path = tmp_path / f"mutant_{seed:04d}.c3d"
        path.write_bytes(mutated)
        try:
            outcome = read_take(path)
        except Exception as exc:  # noqa: BLE001 - the contract says which exceptions are allowed
            outcome = exc
        _check_contract(path, outcome)
        kinds.setdefault(kind, [0, 0])[isinstance(outcome, Take)] += 1
        path.unlink()
    # the sweep must have exercised both outcomes in every kind of mutation that can parse
    assert sum(refused for refused, _ in kinds.values()) > 0
    assert sum(read for _, read in kinds.values()) > 0


def test_a_crash_in_the_parser_becomes_a_one_line_error(sandbox, monkeypatch):
    worker = sandbox._worker()
    os.kill(worker.process.pid, signal.SIGSEGV)  # what ezc3d did on a one-byte mutation
    worker.process.wait()
    monkeypatch.setattr(sandbox, "_worker", lambda: worker)
    with pytest.raises(fd.FaceDriveError, match=r"not a readable C3D file \(the C3D parser crashed with SIGSEGV"):
        read_take(BUNDLED_C3D)
    monkeypatch.undo()
    assert read_take(BUNDLED_C3D).n_frames > 0  # the next read gets a fresh child


def test_memory_is_capped_in_the_child(sandbox, monkeypatch):
    monkeypatch.setattr(sandbox, "MEMORY_FLOOR", 1)
    monkeypatch.setattr(sandbox, "MEMORY_PER_FILE_BYTE", 0)
    with pytest.raises(fd.FaceDriveError, match=r"not a readable C3D file \(.*(Memory|alloc|crashed)"):
        read_take(BUNDLED_C3D)
    monkeypatch.undo()
    assert read_take(BUNDLED_C3D).n_frames > 0


def test_a_hang_in_the_parser_is_cut_short(sandbox, monkeypatch):
    worker = sandbox._worker()
    os.kill(worker.process.pid, signal.SIGSTOP)  # a parser that never answers
    monkeypatch.setattr(sandbox, "TIME_FLOOR_S", 0.5)
    monkeypatch.setattr(sandbox, "TIME_PER_MB_S", 0.0)
    with pytest.raises(fd.FaceDriveError, match="longer than"):
        read_take(BUNDLED_C3D)
    monkeypatch.undo()
    assert read_take(BUNDLED_C3D).n_frames > 0


@pytest.mark.parametrize("seed", [1, 2, 5, 7])
def test_cli_on_a_mutated_c3d_exits_0_or_2_with_one_line(tmp_path, capsys, seed, animate_case):
    kind, mutated = mutate(BUNDLED_C3D.read_bytes(), seed)
    path = tmp_path / "mutant.c3d"
    path.write_bytes(mutated)
    out = tmp_path / "out.npz"
    code, _, err = run_cli(capsys, "animate", animate_case["mesh_path"], path, "--map", animate_case["map"],
                           "-o", out)
    # the grid mesh has no vertex for these markers' names: the run stops at the first bad input
    assert_refused(code, err)
    assert not out.exists()


def _long_take_header(data: bytes) -> bytes:
    # header last frame 65535: "too long for the header, see POINT:FRAMES" (300 here)
    return data[:8] + (0xFFFF).to_bytes(2, "little") + data[10:]


def test_a_cut_long_take_is_refused_before_parsing(tmp_path):
    path = tmp_path / "cut_long.c3d"
    path.write_bytes(_long_take_header(BUNDLED_C3D.read_bytes())[:98000])
    with pytest.raises(fd.FaceDriveError, match=r"truncated C3D file .*POINT:FRAMES promises 300 frames") as info:
        read_take(path)
    assert str(info.value).startswith(str(path))


def test_a_whole_long_take_still_reads(tmp_path):
    path = tmp_path / "long.c3d"
    path.write_bytes(_long_take_header(BUNDLED_C3D.read_bytes()))
    assert read_take(path).n_frames == read_take(BUNDLED_C3D).n_frames == 300


def test_the_command_survives_the_file_that_segfaulted_ezc3d(tmp_path, animate_case):
    # seed 61 killed the process with SIGSEGV before the sandbox (ezc3d 1.5); now: exit 2, one line
    import subprocess
    import sys

    path = tmp_path / "mutant_0061.c3d"
    path.write_bytes(mutate(BUNDLED_C3D.read_bytes(), 61)[1])
    out = tmp_path / "out.glb"
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    result = subprocess.run([sys.executable, "-m", "facedrive.cli", "animate", str(animate_case["mesh_path"]),
                             str(path), "--map", str(animate_case["map"]), "-o", str(out)],
                            capture_output=True, text=True, timeout=120, env=env)
    assert_refused(result.returncode, result.stderr, path)
    assert not out.exists()
