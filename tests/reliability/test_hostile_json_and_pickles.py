"""Hostile JSON and pickled arrays: refused by file name, never a RecursionError, a ValueError or a pickle load.

Every JSON input (marker maps, landmarks, regions, batch manifests, a GLB's JSON chunk, a
raw cache's header) goes through ``facedrive.limits.load_json``; every NumPy input (takes,
rigs, priors and training sets, caches, positions) through ``load_npy`` / ``load_npz``,
which refuse object arrays instead of unpickling them.
"""

from __future__ import annotations

import json
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

import facedrive as fd
from facedrive import limits
from facedrive.export import read_glb
from facedrive.export.cache import read_point_cache
from facedrive.motion import read_marker_map

from tests.reliability.conftest import REPO, assert_refused, run_cli

DEEP = 100_000


def _hostile_documents():
    """JSON texts no reader may fail on with anything but a one-line refusal naming the file."""
    return {
        "deep_list": "[" * DEEP + "]" * DEEP,
        "deep_object": '{"a":' * DEEP + "1" + "}" * DEEP,
        "deep_inside_a_value": '{"a": ' + "[" * DEEP + "]" * DEEP + "}",
        "huge_integer": '{"a": ' + "7" * 5000 + "}",
        "huge_negative_integer": '{"a": [-' + "7" * 5000 + "]}",
    }


@pytest.mark.parametrize("name", sorted(_hostile_documents()))
def test_the_safe_loader_refuses_hostile_json_by_name(name):
    with pytest.raises(fd.FaceDriveError) as info:
        limits.load_json(f"{name}.json", text=_hostile_documents()[name])
    assert str(info.value).startswith(f"{name}.json: ") and "\n" not in str(info.value)


def test_brackets_inside_strings_are_not_nesting():
    text = json.dumps({"label": "[" * 1000 + '\\"{' * 500, "list": [[1], [2]]})
    assert limits.load_json("x.json", text=text)["list"] == [[1], [2]]


def test_no_reader_parses_json_without_the_safe_loader():
    # the one way JSON is read from a user's file; json.loads stays only where facedrive reads its own output
    allowed = {"limits.py", "validate.py", "review.py"}  # validate: the node validator's report; review: after read_glb
    offenders = []
    for source in (REPO / "src" / "facedrive").rglob("*.py"):
        if source.name not in allowed and ("json.load(" in source.read_text() or "json.loads(" in source.read_text()):
            offenders.append(source.name)
    assert not offenders


def test_every_json_input_of_the_commands_refuses_hostile_json(tmp_path, capsys, animate_case):
    for name, text in _hostile_documents().items():
        bad = tmp_path / f"{name}.json"
        bad.write_text(text)
        with pytest.raises(fd.FaceDriveError, match=str(bad)):
            read_marker_map(bad)
        code, _, err = run_cli(capsys, "animate", animate_case["mesh_path"], animate_case["take"], "--map", bad,
                               "-o", tmp_path / "out.npz")
        assert_refused(code, err, bad)
        code, _, err = run_cli(capsys, "animate", *animate_case["common"], "--scaling", "region", "--regions", bad,
                               "-o", tmp_path / "out.npz")
        assert_refused(code, err, bad)
        code, _, err = run_cli(capsys, "batch", bad, "-o", tmp_path / "batch_out")
        assert_refused(code, err, bad)
    assert not (tmp_path / "out.npz").exists()


def _glb_with_json(path: Path, text: str) -> Path:
    chunk = text.encode() + b" " * (-len(text) % 4)
    body = struct.pack("<II", len(chunk), 0x4E4F534A) + chunk + struct.pack("<II", 0, 0x004E4942)
    path.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)
    return path


def test_a_glb_json_chunk_and_a_raw_cache_header_refuse_hostile_json(tmp_path):
    from facedrive.export.cache import RAW_HEADER_BYTES

    for name, text in _hostile_documents().items():
        glb = _glb_with_json(tmp_path / f"{name}.glb", text)
        with pytest.raises(fd.FaceDriveError, match=f"{glb}: ") as info:
            read_glb(glb)
        assert "\n" not in str(info.value)
        if len(text) <= RAW_HEADER_BYTES:
            raw = tmp_path / f"{name}.raw"
            raw.write_bytes(text.encode().ljust(RAW_HEADER_BYTES))
            with pytest.raises(fd.FaceDriveError, match=f"{raw}: "):
                read_point_cache(raw)


# ----------------------------------------------------------------------------- pickles


def _object_npz(path: Path, **arrays) -> Path:
    np.savez(path, **arrays)  # np.savez pickles object arrays: exactly what a hostile file holds
    return path


def test_an_object_array_is_refused_by_name_in_every_npz_reader(tmp_path, capsys, animate_case):
    from facedrive.export import load_rig
    from facedrive.motion import read_take
    from facedrive.prior import load_training

    mesh = animate_case["mesh"]
    hostile = np.array([{"x": 1}, None], dtype=object)
    take = _object_npz(tmp_path / "take.npz", positions=hostile)
    rig = _object_npz(tmp_path / "rig.npz", names=np.array(["a"]), deltas=hostile)
    prior = _object_npz(tmp_path / "prior.npz", displacements=hostile)
    cache = _object_npz(tmp_path / "cache.npz", vertices=hostile, faces=hostile, frame_rate=30.0)
    for path, read in ((take, read_take), (rig, lambda p: load_rig(p, mesh.n_vertices)),
                       (prior, lambda p: load_training(p, mesh)), (cache, read_point_cache)):
        with pytest.raises(fd.FaceDriveError, match="never loads pickles") as info:
            read(path)
        assert str(path) in str(info.value)
    for option, path in (("--rig", rig), ("--prior", prior)):
        code, _, err = run_cli(capsys, "animate", *animate_case["common"], option, path, "-o", tmp_path / "o.glb")
        assert_refused(code, err, path)
    code, _, err = run_cli(capsys, "animate", animate_case["mesh_path"], take, "--map", animate_case["map"],
                           "-o", tmp_path / "o.glb")
    assert_refused(code, err, take)


def test_an_object_npy_is_refused_by_name(tmp_path):
    path = tmp_path / "positions.npy"
    np.save(path, np.array([None, 1], dtype=object), allow_pickle=True)
    with pytest.raises(fd.FaceDriveError, match="never loads pickles"):
        limits.load_npy(path)


def test_no_reader_loads_a_pickle():
    found = subprocess.run(["git", "grep", "-n", "-E", r"allow_pickle\s*=\s*True|pickle\.loads?\(", "--", "src"],
                           cwd=REPO, capture_output=True, text=True).stdout.splitlines()
    # the C3D sandbox talks to its own child process over a pipe; no file's bytes are unpickled
    assert [line for line in found if "_c3d_sandbox.py" not in line] == []
