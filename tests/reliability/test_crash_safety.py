"""Writes survive kill -9 and races: the old output or the complete new one, never a mix or nothing.

A child process is killed at every step of a folder replacement (and at random moments
of real writes); the next writer (or ``recover_folder``) must find the folder whole and
delete every leftover. Two processes racing on one target: the loser gets a one-line
``FaceDriveError``, never a raw ``OSError``. Replaced files keep their mode; new ones
follow the umask.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import facedrive as fd
from facedrive import files
from facedrive.export import write_obj_sequence

from tests.helpers import quad_grid
from tests.reliability.conftest import run_python

KILL_AT_STEP = r'''
import os, shutil, signal, sys
from pathlib import Path
import facedrive.files as files

target, step = Path(sys.argv[1]), int(sys.argv[2])
renames = 0
real_rename, real_rmtree = os.rename, shutil.rmtree

def die():
    os.kill(os.getpid(), signal.SIGKILL)

def rename(a, b):
    global renames
    renames += 1
    if renames == step:
        die()
    real_rename(a, b)

def rmtree(path, *args, **kwargs):
    if step == 4 and ".facedrive-old." in str(path):
        (Path(path) / "frame_00000.obj").unlink()  # half deleted, then killed
        die()
    real_rmtree(path, *args, **kwargs)

os.rename, shutil.rmtree = rename, rmtree
with files.atomic_folder(target) as staging:
    for i in range(3):
        (staging / f"frame_{i:05d}.obj").write_text("new")
        if step == 0 and i == 1:
            die()  # half-way through writing the new frames
'''


def _old_folder(parent):
    folder = parent / "seq"
    folder.mkdir()
    for i in range(3):
        (folder / f"frame_{i:05d}.obj").write_text("old")
    return folder


def _contents(folder):
    return {p.name: p.read_text() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("step, expected", [(0, "old"), (1, "old"), (2, "old"), (3, "new"), (4, "new")])
def test_kill_at_every_step_of_a_folder_replacement(tmp_path, step, expected):
    folder = _old_folder(tmp_path)
    result = run_python(KILL_AT_STEP, str(folder), str(step))
    assert result.returncode == -signal.SIGKILL, result.stderr
    # before recovery the folder may be missing (steps 3), but something restorable is there
    leftovers = [p.name for p in tmp_path.iterdir() if p.name != "seq"]
    assert leftovers, "a killed replacement leaves its staging or old folder behind"
    files.recover_folder(folder)
    assert _contents(folder) == {f"frame_{i:05d}.obj": expected for i in range(3)}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_the_next_write_recovers_and_cleans_up(tmp_path):
    folder = _old_folder(tmp_path)
    assert run_python(KILL_AT_STEP, str(folder), "3").returncode == -signal.SIGKILL
    assert not folder.exists()  # killed between moving the old aside and moving the new in
    mesh = quad_grid(4, 4)
    write_obj_sequence(folder, mesh, np.stack([mesh.vertices, mesh.vertices + 1.0]))
    assert sorted(p.name for p in folder.iterdir()) == ["frame_00000.obj", "frame_00001.obj"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


WRITE_SEQUENCE_FOREVER = r'''
import sys, numpy as np
from facedrive.export import write_obj_sequence
from tests.helpers import quad_grid
mesh = quad_grid(60, 60)
frames = np.stack([mesh.vertices + 0.01 * i for i in range(8)])
print("ready", flush=True)
while True:
    write_obj_sequence(sys.argv[1], mesh, frames)
'''


def test_sigkill_at_random_moments_of_real_sequence_writes(tmp_path):
    mesh = quad_grid(60, 60)
    folder = tmp_path / "seq"
    frames = np.stack([mesh.vertices + 0.01 * i for i in range(8)])
    write_obj_sequence(folder, mesh, frames)
    expected = _contents(folder)
    rng = np.random.default_rng(12)
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    for delay in rng.uniform(0.05, 0.6, size=4):
        child = subprocess.Popen([sys.executable, "-c", WRITE_SEQUENCE_FOREVER, str(folder)], env=env,
                                 stdout=subprocess.PIPE, text=True)
        assert child.stdout.readline().strip() == "ready"
        time.sleep(delay)
        child.kill()
        child.wait()
        files.recover_folder(folder)
        assert _contents(folder) == expected  # every writer writes the same frames: whole or nothing
        assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


KILL_DURING_FILE_WRITE = r'''
import os, signal, sys
from facedrive.files import atomic_write
def write(tmp):
    tmp.write_bytes(b"half a GLB")
    os.kill(os.getpid(), signal.SIGKILL)
atomic_write(sys.argv[1], write)
'''


def test_kill_during_a_file_write_keeps_the_old_file_and_the_next_write_cleans_up(tmp_path):
    target = tmp_path / "take.glb"
    target.write_bytes(b"the old take")
    assert run_python(KILL_DURING_FILE_WRITE, str(target)).returncode == -signal.SIGKILL
    assert target.read_bytes() == b"the old take"
    partial = [p.name for p in tmp_path.iterdir() if p.name.startswith(".take.glb.facedrive-partial.")]
    assert len(partial) == 1 and partial[0].endswith(".glb")
    lock = [p.name for p in tmp_path.iterdir() if p.name == ".take.glb.facedrive-lock"]
    assert lock, "the killed writer's lock is left (and named as facedrive's)"
    files.atomic_write(target, lambda tmp: tmp.write_bytes(b"the new take"))
    assert target.read_bytes() == b"the new take"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["take.glb"]


RACE = r'''
import os, sys, time, numpy as np
import facedrive as fd
from facedrive.export import write_obj_sequence
from tests.helpers import quad_grid
mesh = quad_grid(20, 20)
frames = np.stack([mesh.vertices + float(sys.argv[2])] * 4)
print("ready", flush=True)
while not os.path.exists(sys.argv[4]):  # start together
    time.sleep(0.001)
refused = 0
for _ in range(int(sys.argv[3])):
    try:
        write_obj_sequence(sys.argv[1], mesh, frames)
    except fd.FaceDriveError as exc:
        assert "another process is writing" in str(exc), str(exc)
        refused += 1
print(refused)
'''


def test_two_processes_racing_on_one_folder(tmp_path):
    folder, start = tmp_path / "seq", tmp_path.parent / f"{tmp_path.name}.start"
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    children = [subprocess.Popen([sys.executable, "-c", RACE, str(folder), str(offset), "40", str(start)], env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for offset in (0, 5)]
    for child in children:
        assert child.stdout.readline().strip() == "ready"
    start.touch()
    results = [child.communicate(timeout=120) + (child.returncode,) for child in children]
    start.unlink()
    for _out, err, code in results:
        assert code == 0, err  # no raw OSError / FileNotFoundError escaped
        assert "Traceback" not in err
    assert sum(int(out) for out, _, _ in results) > 0, "the writers never met: the race was not exercised"
    # whoever finished last, the folder holds one writer's complete sequence
    frames = [fd.load_mesh(p).vertices for p in sorted(folder.iterdir())]
    assert len(frames) == 4
    offset = frames[0][0, 0] - quad_grid(20, 20).vertices[0, 0]
    assert all(np.allclose(f, quad_grid(20, 20).vertices + offset) for f in frames)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_a_second_writer_gets_a_clear_error_while_the_first_holds_the_folder(tmp_path):
    folder = tmp_path / "seq"
    with files.atomic_folder(folder) as staging:
        (staging / "frame_00000.obj").write_text("first")
        other = run_python(
            "import sys\nfrom facedrive.files import atomic_folder\n"
            "with atomic_folder(sys.argv[1]):\n    pass\n", str(folder))
    assert other.returncode == 1
    last = other.stderr.strip().splitlines()[-1]
    # OutputBusy: the FaceDriveError that says another writer holds the output (a cache may leave it to that one)
    assert last.startswith("facedrive.files.OutputBusy: ") and "another process is writing it" in last
    assert issubclass(files.OutputBusy, fd.FaceDriveError)
    assert str(folder) in last
    assert _contents(folder) == {"frame_00000.obj": "first"}


@pytest.fixture
def umask():
    def set_mask(mask):
        os.umask(mask)

    old = os.umask(0o022)
    yield set_mask
    os.umask(old)


@pytest.mark.parametrize("mask, file_mode, folder_mode", [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700),
                                                           (0o002, 0o664, 0o775)])
def test_new_files_and_folders_follow_the_umask(tmp_path, umask, mask, file_mode, folder_mode):
    umask(mask)
    files.atomic_write(tmp_path / "a.txt", lambda tmp: tmp.write_text("x"))
    mesh = quad_grid(3, 3)
    write_obj_sequence(tmp_path / "seq", mesh, mesh.vertices[None])
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == file_mode
    assert (tmp_path / "seq").stat().st_mode & 0o777 == folder_mode
    assert (tmp_path / "seq" / "frame_00000.obj").stat().st_mode & 0o777 == file_mode


def test_replacing_keeps_the_mode_of_what_is_replaced(tmp_path, umask):
    secret = tmp_path / "result.obj"
    secret.write_text("old")
    secret.chmod(0o600)
    mesh = quad_grid(3, 3)
    fd.save_mesh(secret, mesh)
    assert secret.stat().st_mode & 0o777 == 0o600
    folder = tmp_path / "seq"
    write_obj_sequence(folder, mesh, mesh.vertices[None])
    folder.chmod(0o750)
    write_obj_sequence(folder, mesh, mesh.vertices[None] + 1.0)
    assert folder.stat().st_mode & 0o777 == 0o750


def test_leftovers_of_facedrive_0_1_are_recovered(tmp_path):
    # 0.1 moved the old sequence to .seq.old.XXXXXXXX/seq, then the new one in: a kill between left no seq/
    retired = tmp_path / ".seq.old.k2j4h5g6"
    (retired / "seq").mkdir(parents=True)
    (retired / "seq" / "frame_00000.obj").write_text("old")
    files.recover_folder(tmp_path / "seq")
    assert _contents(tmp_path / "seq") == {"frame_00000.obj": "old"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_recovery_leaves_look_alike_names_of_other_folders_alone(tmp_path):
    (tmp_path / "seq").mkdir()
    keep = [tmp_path / ".seq.old.notatoken", tmp_path / ".seq2.staging.abcdefgh", tmp_path / ".other.old.abcdefgh"]
    for path in keep:
        path.mkdir()
    files.recover_folder(tmp_path / "seq")
    assert all(path.exists() for path in keep)


def test_a_failing_disk_names_the_target_and_leaves_nothing(tmp_path):
    import errno

    def full_disk(tmp):
        tmp.write_bytes(b"half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp))

    target = tmp_path / "take.glb"
    target.write_bytes(b"old")
    with pytest.raises(fd.FaceDriveError, match="No space left") as info:
        files.atomic_write(target, full_disk)
    assert str(info.value).startswith(f"{target}: cannot write")
    with pytest.raises(fd.FaceDriveError, match="No space left"), files.atomic_folder(tmp_path / "seq") as staging:
        full_disk(staging / "frame_00000.obj")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["take.glb"]
    assert target.read_bytes() == b"old"


WRITE_GLB_FOREVER = r'''
import sys, numpy as np
from facedrive.export import write_glb
from tests.helpers import quad_grid
mesh = quad_grid(60, 60)
frames = np.stack([mesh.vertices + 0.01 * np.sin(i) for i in range(40)])
print("ready", flush=True)
while True:
    write_glb(sys.argv[1], mesh, frames, 30.0)
'''


def test_sigkill_at_random_moments_of_real_glb_writes(tmp_path):
    from facedrive.export import read_glb, write_glb

    mesh = quad_grid(60, 60)
    frames = np.stack([mesh.vertices + 0.01 * np.sin(i) for i in range(40)])
    target = tmp_path / "take.glb"
    write_glb(target, mesh, frames, 30.0)
    expected = read_glb(target)
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    for delay in np.random.default_rng(7).uniform(0.05, 0.8, size=3):
        child = subprocess.Popen([sys.executable, "-c", WRITE_GLB_FOREVER, str(target)], env=env,
                                 stdout=subprocess.PIPE, text=True)
        assert child.stdout.readline().strip() == "ready"
        time.sleep(delay)
        child.kill()
        child.wait()
        back = read_glb(target)  # never a truncated file: a complete GLB that decodes to the same frames
        # (to rounding: the child's single-threaded eigensolver may differ from this process's in the last bits)
        np.testing.assert_allclose(back.frames, expected.frames, rtol=0, atol=1e-6)
    write_glb(target, mesh, frames, 30.0)  # the next write deletes what the killed writers left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["take.glb"]
