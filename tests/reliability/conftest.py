"""Shared set-up for the reliability suite: small real inputs and the contract every bad input must meet.

The contract (issue 12): a bad input gives exit code 2 and exactly one stderr line
``facedrive: error: ...`` naming the file or argument, no traceback, nothing created or
changed in the working folder, and the inputs untouched.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import facedrive as fd
from facedrive.cli import main
from facedrive.motion import Take, write_trc

from tests.helpers import quad_grid

REPO = Path(__file__).resolve().parents[2]
BUNDLED_C3D = REPO / "src" / "facedrive" / "data" / "takes" / "synthetic_talk_10s.c3d"
MARKER_VERTICES = {"a": 0, "b": 7, "c": 27, "d": 48, "e": 55, "f": 30}


def snapshot(folder: Path) -> dict[str, str]:
    """Every path under ``folder`` (hidden ones too) with a digest of its bytes and its mode."""
    state = {}
    for path in sorted(folder.rglob("*")):
        key = str(path.relative_to(folder))
        if path.is_symlink():
            state[key] = f"link to {os.readlink(path)}"
        elif path.is_dir():
            state[key] = f"dir {oct(path.stat().st_mode & 0o777)}"
        elif not path.is_file():  # a FIFO or a device: reading it would block or never end
            state[key] = f"special {oct(path.lstat().st_mode)}"
        else:
            state[key] = hashlib.sha256(path.read_bytes()).hexdigest() + f" {oct(path.stat().st_mode & 0o777)}"
    return state


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_refused(code: int, err: str, *names: str) -> None:
    """Exit 2, one line ``facedrive: error: ...`` that names each of ``names``, no traceback."""
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("facedrive: error: "), err
    assert "Traceback" not in err and "internal error" not in err
    for name in names:
        assert str(name) in lines[0], f"{name!r} not named in: {lines[0]}"


def run_python(code: str, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=timeout,
                          env=env)


@pytest.fixture
def animate_case(tmp_path):
    """A small grid mesh (cm), a 12-frame TRC take (mm) of six markers on it, and the marker map."""
    mesh = quad_grid(8, 7)
    mesh_path = tmp_path / "grid.obj"
    fd.save_mesh(mesh_path, mesh)
    names = list(MARKER_VERTICES)
    rest = mesh.vertices[list(MARKER_VERTICES.values())] * 10.0  # cm -> mm
    wave = np.sin(np.linspace(0, np.pi, 12))[:, None, None]
    positions = rest[None] + wave * np.array([0.0, 0.0, 1.0])
    take_path = tmp_path / "take.trc"
    write_trc(take_path, Take(positions, names, frame_rate=30.0, units="mm"))
    map_path = tmp_path / "map.json"
    map_path.write_text(json.dumps(MARKER_VERTICES))
    common = [mesh_path, take_path, "--map", map_path, "--no-stabilise", "--no-align", "--scaling", "off"]
    return {"dir": tmp_path, "mesh": mesh, "mesh_path": mesh_path, "take": take_path, "map": map_path,
            "common": common, "positions": positions, "names": names}
