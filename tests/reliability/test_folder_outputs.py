"""Outputs that share a folder never delete each other (issue 17).

The class: a frame folder is replaced as a whole, so (1) a manifest whose outputs overlap
(one inside another's folder, or the same output spelled twice) is refused up front,
naming both rows, and (2) a folder swap never deletes an entry it was not told it may
replace: one present when the swap comes stops the swap, one that appears during the
swap is moved into the new folder.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import facedrive as fd
from facedrive import files
from facedrive.export.stream import FrameFolderWriter

from tests.helpers import quad_grid

batch = pytest.importorskip("facedrive.batch")


def _manifest(folder, outputs, extra=None):
    rows = [{"take": "t.c3d", "mesh": "m.obj", "map": "map.json", "output": o} for o in outputs]
    for row, more in zip(rows, extra or [], strict=False):
        row.update(more)
    path = folder / "manifest.json"
    path.write_text(json.dumps({"takes": rows}))
    return path


@pytest.mark.parametrize("outputs, extra", [
    (["shots", "shots/t2.npz"], None),  # a take writes into another's frame folder
    (["a/b/c.npz", "a/b"], None),  # the folder comes second
    (["deep/er/x.npz", "deep"], None),  # an ancestor further up
    (["x.npz", "./sub/../x.npz"], None),  # one output spelled twice
    (["frames", "t.npz"], [{}, {"preview": "frames/t.png"}]),  # a preview inside another's folder
    (["t.npz", "u.npz"], [{"preview": "p.png"}, {"preview": "p.png"}]),  # one preview for two takes
])
def test_overlapping_outputs_are_refused_up_front_naming_both(tmp_path, outputs, extra):
    with pytest.raises(fd.FaceDriveError, match=r"take 1: .*take 0") as info:
        batch.read_manifest(_manifest(tmp_path, outputs, extra), tmp_path / "out")
    assert "manifest.json" in str(info.value)
    assert not (tmp_path / "out").exists()


def test_separate_folders_and_siblings_are_fine(tmp_path):
    takes = batch.read_manifest(_manifest(tmp_path, ["shots", "shots2/t.npz", "shots.npz", "a/b.npz", "a/c.npz"]),
                                tmp_path / "out")
    assert len(takes) == 5


def _frames_folder(parent):
    folder = parent / "shots"
    folder.mkdir()
    (folder / "frame_00000.obj").write_text("old")
    return folder


def test_a_foreign_file_present_when_the_swap_comes_stops_the_swap(tmp_path):
    folder = _frames_folder(tmp_path)
    frames_only = files.atomic_folder(folder, replaceable=lambda n: n.startswith("frame_"))
    with pytest.raises(fd.FaceDriveError, match="t2.npz, which is not an output this write replaces"), \
            frames_only as staging:
        (staging / "frame_00000.obj").write_text("new")
        files.atomic_write(folder / "t2.npz", lambda tmp: tmp.write_bytes(b"another take"))  # finishes meanwhile
    assert (folder / "t2.npz").read_bytes() == b"another take"
    assert (folder / "frame_00000.obj").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shots"]


def test_a_foreign_file_that_appears_during_the_swap_moves_into_the_new_folder(tmp_path, monkeypatch):
    folder = _frames_folder(tmp_path)
    real_rename = os.rename

    def rename(a, b):
        real_rename(a, b)
        if ".facedrive-old." in str(b):  # the old folder has just been moved aside: another writer lands in it
            with open(os.path.join(b, "t2.npz"), "wb") as handle:
                handle.write(b"another take")

    monkeypatch.setattr(files.os, "rename", rename)
    with files.atomic_folder(folder, replaceable=lambda n: n.startswith("frame_")) as staging:
        (staging / "frame_00000.obj").write_text("new")
    monkeypatch.undo()
    assert (folder / "t2.npz").read_bytes() == b"another take"
    assert (folder / "frame_00000.obj").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shots"]


def test_a_streamed_frame_folder_never_deletes_what_another_take_wrote_into_it(tmp_path):
    mesh = quad_grid(4, 4)
    folder = tmp_path / "shots"
    fd.export.write_obj_sequence(folder, mesh, np.stack([mesh.vertices] * 2))
    writer = FrameFolderWriter(folder, mesh, 2, 30.0)
    writer.write(np.stack([mesh.vertices + 1.0] * 2))
    files.atomic_write(folder / "t2.npz", lambda tmp: tmp.write_bytes(b"another take"))  # row 1 finishes first
    with pytest.raises(fd.FaceDriveError, match="t2.npz"):
        writer.close()
    assert (folder / "t2.npz").read_bytes() == b"another take"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shots"]
