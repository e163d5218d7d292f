"""Locks, temporaries, modes and full disks, for every writer (issue 17).

The classes, each checked on every output kind ``facedrive animate`` writes (``.npz``,
``.raw`` and USD streamed, ``.glb`` whole, a folder of frames):

* locks and temporaries are created in the output's own folder without following links:
  a symlink planted at the lock's name or a temporary's name creates nothing where it
  points;
* they are named after their owner (``.NAME.facedrive-KIND.HOST.PID.XXXXXXXX``); what a
  ``kill -9`` leaves is removed by the next run, which says so on stderr, and nothing else
  is touched;
* a replaced output keeps its mode; a new one gets the umask's;
* a second writer of an output being written is refused: "another process is writing it";
* a full disk, a quota or a file-size limit is a one-line error naming the output, exit 2,
  with nothing left behind and the old output untouched.
"""

from __future__ import annotations

import errno
import json
import os
import pathlib
import signal
import stat

import pytest

import facedrive as fd
from facedrive import files
from facedrive.export.stream import FrameFolderWriter, NpzFrameWriter, RawFrameWriter

from tests.reliability.conftest import assert_refused, run_cli, run_python

KINDS = ["out.npz", "out.raw", "out.usdc", "out.glb", "frames"]


def _needs(output):
    if output.endswith(".usdc"):
        pytest.importorskip("pxr", reason="USD output needs usd-core")


def _ours(folder: pathlib.Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".facedrive-" in p.name)


def _dead_pid() -> int:
    result = run_python("import os; print(os.getpid())")
    return int(result.stdout)


def _old_output(path: pathlib.Path, mode: int | None = None) -> bytes:
    """An existing output of the kind ``path`` names; returns what must survive a failed write."""
    if path.suffix:
        path.write_bytes(b"the old output")
        if mode is not None:
            path.chmod(mode)
        return path.read_bytes()
    path.mkdir()
    (path / "frame_00000.obj").write_text("old frame")
    if mode is not None:
        path.chmod(mode)
    return (path / "frame_00000.obj").read_bytes()


def _content(path: pathlib.Path) -> bytes:
    return path.read_bytes() if path.suffix else (path / "frame_00000.obj").read_bytes()


# ----------------------------------------------------------------------------- links are never followed


@pytest.mark.parametrize("output", KINDS)
@pytest.mark.parametrize("lock_name", [".{}.facedrive-lock", ".{}.lock"])
def test_a_link_planted_at_the_lock_creates_nothing_where_it_points(animate_case, capsys, output, lock_name):
    _needs(output)
    folder, victim = animate_case["dir"], animate_case["dir"] / "elsewhere" / "victim"
    victim.parent.mkdir()
    (folder / lock_name.format(output)).symlink_to(victim)
    code, _, err = run_cli(capsys, "animate", *animate_case["common"], "-o", folder / output, "--quiet")
    assert not victim.exists() and list(victim.parent.iterdir()) == []
    if lock_name.endswith("facedrive-lock"):  # facedrive's own lock name: refused by name
        assert_refused(code, err, output, "symbolic link")
        assert not (folder / output).exists()
    else:  # an older version's lock name is not facedrive's any more: left alone, not followed
        assert code == 0, err
    assert (folder / lock_name.format(output)).is_symlink()  # the planted link itself is not removed either


@pytest.mark.parametrize("planted", ["fifo", "folder"])
def test_a_fifo_or_a_folder_at_the_lock_is_refused_by_name_without_blocking(tmp_path, planted):
    """Not a link, yet not facedrive's either: a FIFO (opening it must not wait for a reader) or a folder."""
    lock = tmp_path / ".out.npz.facedrive-lock"
    os.mkfifo(lock) if planted == "fifo" else lock.mkdir()
    with pytest.raises(fd.FaceDriveError, match=r"out.npz: its lock .* is (not a plain file|a folder)"):
        files.atomic_write(tmp_path / "out.npz", lambda tmp: tmp.write_bytes(b"x"))
    assert not (tmp_path / "out.npz").exists() and (lock.is_dir() or lock.is_fifo())
    assert _ours(tmp_path) == [lock.name]  # nothing of ours beside what was planted


def test_a_hard_link_at_the_lock_is_refused_not_written(tmp_path):
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me")
    os.link(precious, tmp_path / ".out.npz.facedrive-lock")
    with pytest.raises(fd.FaceDriveError, match="not a plain file of its own"):
        files.atomic_write(tmp_path / "out.npz", lambda tmp: tmp.write_bytes(b"x"))
    assert precious.read_text() == "keep me"


def test_a_link_planted_at_a_temporary_name_is_not_followed(tmp_path, monkeypatch):
    # an adversary who guesses the next name and plants a link there just before it is created
    victim = tmp_path / "victim"
    planted = []

    def guessed(nbytes, real=files.secrets.token_hex):
        token = real(nbytes)
        if not planted:
            for name in (f".out.glb.facedrive-partial.{files.HOST}.{os.getpid()}.{token}.glb",
                         f".seq.facedrive-staging.{files.HOST}.{os.getpid()}.{token}"):
                (tmp_path / name).symlink_to(victim)
                planted.append(tmp_path / name)
        return token

    monkeypatch.setattr(files.secrets, "token_hex", guessed)
    files.atomic_write(tmp_path / "out.glb", lambda tmp: tmp.write_bytes(b"new"))
    assert (tmp_path / "out.glb").read_bytes() == b"new" and not victim.exists()
    assert planted[0].is_symlink()  # O_EXCL met the link and took the next name
    planted.clear()
    with files.atomic_folder(tmp_path / "seq") as staging:
        (staging / "frame_00000.obj").write_text("v 0 0 0\n")
    assert not victim.exists() and planted[1].is_symlink()


# ----------------------------------------------------------------------------- what a killed run leaves

KILL_BEFORE_PUBLISHING = r'''
import os, signal, sys
real_replace, real_rename = os.replace, os.rename

def die_before(real):
    def move(a, b):
        if ".facedrive-partial" in str(a) or ".facedrive-staging" in str(a):
            os.kill(os.getpid(), signal.SIGKILL)  # the temporary complete, the lock held: the worst moment
        return real(a, b)
    return move

os.replace, os.rename = die_before(real_replace), die_before(real_rename)
if sys.argv[1] == "batch-threads":
    from facedrive.batch import read_manifest, run_batch
    run_batch(read_manifest(sys.argv[2], sys.argv[3]), sys.argv[3], workers=1, processes=False)
else:
    from facedrive.cli import main
    sys.exit(main(sys.argv[1:]))
'''


@pytest.mark.parametrize("output", KINDS)
def test_kill_9_of_animate_leaves_debris_that_the_rerun_removes_and_reports(animate_case, capsys, output):
    _needs(output)
    folder = animate_case["dir"]
    before = sorted(p.name for p in folder.iterdir())
    argv = ["animate", *map(str, animate_case["common"]), "-o", str(folder / output), "--quiet"]
    killed = run_python(KILL_BEFORE_PUBLISHING, *argv)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    debris = _ours(folder)
    assert debris and not (folder / output).exists()
    code, out, err = run_cli(capsys, *argv)
    assert code == 0, err
    assert "removed" in err  # said on stderr
    assert sorted(p.name for p in folder.iterdir()) == sorted(before + [output])


def test_kill_9_of_a_batch_leaves_debris_that_the_rerun_removes(animate_case, capsys):
    pytest.importorskip("distributed")
    folder, out = animate_case["dir"], animate_case["dir"] / "out"
    rows = [{"take": "take.trc", "mesh": "grid.obj", "map": "map.json", "output": name, "stabilise": False,
             "align": False, "retarget": "off"} for name in ("a.npz", "b.raw")]
    manifest = folder / "manifest.json"
    manifest.write_text(json.dumps({"takes": rows}))
    killed = run_python(KILL_BEFORE_PUBLISHING, "batch-threads", str(manifest), str(out), timeout=120)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert _ours(out)
    from facedrive.batch import read_manifest, run_batch

    with pytest.warns(UserWarning, match="removed") as caught:  # the command line prints these on stderr
        outcomes = run_batch(read_manifest(manifest, out), out, workers=1, processes=False)
    assert all(o.ok for o in outcomes), [o.error for o in outcomes]
    assert len(caught) >= 2  # each take's temporary (and lock) named
    assert sorted(p.name for p in out.iterdir()) == ["a.npz", "b.raw"]


def test_only_dead_owners_debris_is_removed_and_look_alikes_stay(tmp_path):
    dead, host = _dead_pid(), files.HOST
    gone = [f".a.npz.facedrive-partial.{host}.{dead}.0123abcd.npz",
            f".b.raw.facedrive-partial.{host}.{dead}.89abcdef.raw"]
    for name in gone:
        (tmp_path / name).write_bytes(b"half")
    (tmp_path / f".seq.facedrive-staging.{host}.{dead}.0123abcd").mkdir()
    (tmp_path / ".c.glb.facedrive-lock").write_text(f"{host} {dead}\n")
    stay = [f".a.npz.facedrive-partial.{host}.{os.getpid()}.0123abcd.npz",  # a live process's
            f".a.npz.facedrive-partial.other-host.{dead}.0123abcd.npz",  # another host's: we cannot tell
            f".a.npz.facedrive-partial.{host}.{dead}.NOTHEX00.npz",  # not our token
            f".a.npz.partial.{host}.{dead}",  # not our name
            "a.npz.facedrive-partial.x.1.0123abcd",  # not hidden: not ours
            ".notes.facedrive-lock.txt"]
    for name in stay:
        (tmp_path / name).write_bytes(b"someone else's")
    (tmp_path / ".d.npz.facedrive-lock").write_text(f"other-host {dead}\n")
    stay.append(".d.npz.facedrive-lock")
    with pytest.warns(UserWarning, match="removed") as caught:
        removed = files.remove_leftovers(tmp_path)
    assert sorted(p.name for p in removed) == sorted(gone + [f".seq.facedrive-staging.{host}.{dead}.0123abcd",
                                                              ".c.glb.facedrive-lock"])
    assert len(caught) == len(removed)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(stay)


def test_a_held_lock_is_never_removed(tmp_path):
    holder = files.AtomicFile(tmp_path / "a.npz")
    try:
        assert files.remove_leftovers(tmp_path) == []
        assert (tmp_path / ".a.npz.facedrive-lock").exists() and holder.tmp.exists()
    finally:
        holder.discard()
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- modes


@pytest.mark.parametrize("output", KINDS)
def test_a_replaced_output_keeps_its_mode(animate_case, capsys, output):
    _needs(output)
    path = animate_case["dir"] / output
    _old_output(path, 0o600 if path.suffix else 0o700)
    code, _, err = run_cli(capsys, "animate", *animate_case["common"], "-o", path, "--quiet")
    assert code == 0, err
    assert stat.S_IMODE(path.stat().st_mode) == (0o600 if path.suffix else 0o700)
    assert _content(path) != b"the old output"


@pytest.mark.parametrize("output", KINDS)
def test_a_new_output_gets_the_umask_default(animate_case, capsys, output):
    _needs(output)
    path = animate_case["dir"] / output
    old = os.umask(0o027)
    try:
        code, _, err = run_cli(capsys, "animate", *animate_case["common"], "-o", path, "--quiet")
    finally:
        os.umask(old)
    assert code == 0, err
    assert stat.S_IMODE(path.stat().st_mode) == (0o640 if path.suffix else 0o750)


# ----------------------------------------------------------------------------- one writer at a time


def _open_writer(path, mesh):
    if path.suffix == ".npz":
        return NpzFrameWriter(path, mesh, 12, 30.0)
    if path.suffix == ".raw":
        return RawFrameWriter(path, mesh, 12, 30.0)
    if path.suffix == ".usdc":
        from facedrive.export.usd import UsdFrameWriter

        return UsdFrameWriter(path, mesh, 12, 30.0)
    if path.suffix == ".glb":
        return files.AtomicFile(path)  # the GLB writer's lock, held as write_glb holds it
    return FrameFolderWriter(path, mesh, 12, 30.0)


@pytest.mark.parametrize("output", KINDS)
def test_a_second_writer_of_an_output_being_streamed_is_refused(animate_case, capsys, output):
    _needs(output)
    path = animate_case["dir"] / output
    first = _open_writer(path, animate_case["mesh"])
    try:
        code, _, err = run_cli(capsys, "animate", *animate_case["common"], "-o", path, "--quiet")
        assert_refused(code, err, output, "another process is writing it right now")
        with pytest.raises(fd.FaceDriveError, match="another process is writing it right now"):
            _open_writer(path, animate_case["mesh"])
    finally:
        (first.discard if isinstance(first, files.AtomicFile) else first.abort)()
    code, _, err = run_cli(capsys, "animate", *animate_case["common"], "-o", path, "--quiet")
    assert code == 0, err  # once the first is gone, the lock is free


HOLD_A_STREAM = r'''
import sys
from facedrive.export.registry import open_frame_writer
from facedrive.mesh import load_mesh
writer = open_frame_writer(sys.argv[1], load_mesh(sys.argv[2]), 12, 30.0)
print("holding", flush=True)
sys.stdin.readline()
writer.abort()
'''


def test_a_second_process_writing_the_same_stream_is_refused(animate_case, capsys):
    import subprocess
    import sys

    path = animate_case["dir"] / "out.raw"
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    child = subprocess.Popen([sys.executable, "-c", HOLD_A_STREAM, str(path), str(animate_case["mesh_path"])],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert child.stdout.readline().strip() == "holding"
        code, _, err = run_cli(capsys, "animate", *animate_case["common"], "-o", path, "--quiet")
        assert_refused(code, err, "out.raw", "another process is writing it right now")
    finally:
        child.communicate("\n", timeout=30)
    assert not path.exists() and _ours(animate_case["dir"]) == []


# ----------------------------------------------------------------------------- full disk


class _FillingDisk:
    """A file object whose disk fills up after ``room`` bytes."""

    def __init__(self, handle, code, room):
        self._handle, self._code, self._room = handle, code, room

    def write(self, data):
        self._room -= len(data)
        if self._room < 0:
            raise OSError(self._code, os.strerror(self._code))
        return self._handle.write(data)

    def __getattr__(self, name):
        return getattr(self._handle, name)


def _fill_the_disk(monkeypatch, output, code):
    """Make the write layer of ``output``'s writer fail with ``code`` part-way through."""
    def failing(*args, **kwargs):
        raise OSError(code, os.strerror(code))

    if output.endswith((".npz", ".raw")):
        real_open = files.AtomicFile.open
        monkeypatch.setattr(files.AtomicFile, "open", lambda self: _FillingDisk(real_open(self), code, 6000))
    elif output.endswith(".usdc"):
        from facedrive.export.usd import UsdFrameWriter

        monkeypatch.setattr(UsdFrameWriter, "_export_main_layer", failing)
    elif output.endswith(".glb"):
        real = pathlib.Path.write_bytes

        def half(self, data):
            real(self, data[: len(data) // 2])
            failing()

        monkeypatch.setattr(pathlib.Path, "write_bytes", half)
    else:
        real = pathlib.Path.write_text
        calls = []

        def some(self, *args, **kwargs):
            calls.append(self)
            if len(calls) > 3:
                failing()
            return real(self, *args, **kwargs)

        monkeypatch.setattr(pathlib.Path, "write_text", some)


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT, errno.EFBIG])
@pytest.mark.parametrize("output", KINDS)
def test_a_full_disk_names_the_output_exits_2_and_leaves_nothing(animate_case, capsys, monkeypatch, output, code):
    _needs(output)
    folder = animate_case["dir"]
    path = folder / output
    old = _old_output(path)
    before = sorted(p.name for p in folder.iterdir())
    _fill_the_disk(monkeypatch, output, code)
    status, _, err = run_cli(capsys, "animate", *animate_case["common"], "-o", path, "--quiet")
    monkeypatch.undo()
    assert_refused(status, err, str(path), os.strerror(code))
    assert sorted(p.name for p in folder.iterdir()) == before  # no partial, no staging, no lock
    assert _content(path) == old


def test_a_full_disk_in_a_clipped_usd_take_leaves_no_clip_folder(animate_case, monkeypatch):
    pytest.importorskip("pxr", reason="USD output needs usd-core")
    from facedrive.export.usd import UsdFrameWriter

    folder, mesh = animate_case["dir"], animate_case["mesh"]
    before = sorted(p.name for p in folder.iterdir())
    real = UsdFrameWriter._save_clip
    saved = []

    def save_then_fill(self):
        if saved:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        saved.append(1)
        real(self)

    monkeypatch.setattr(UsdFrameWriter, "_save_clip", save_then_fill)
    writer = UsdFrameWriter(folder / "out.usdc", mesh, 12, 30.0, clip_bytes=12 * mesh.n_vertices * 3)
    with pytest.raises(fd.FaceDriveError, match=r"out\.usdc: cannot write \(No space left"):
        writer.write(mesh.vertices[None].repeat(12, axis=0))
    assert sorted(p.name for p in folder.iterdir()) == before


def _kill_worker_before_publishing(flag_folder: str, every_time: bool):
    """A Dask worker plugin: the worker SIGKILLs itself as a take's temporary is about to be renamed into place.

    Once (the first worker to get there leaves a flag file; its restarted successor runs
    normally) or every time. Built here so that cloudpickle ships it by value.
    """
    from distributed import WorkerPlugin

    class KillBeforePublishing(WorkerPlugin):
        def setup(self, worker):
            real_replace, real_rename = os.replace, os.rename

            def die_before(real):
                def move(a, b):
                    flag = pathlib.Path(flag_folder) / "killed-once"
                    if ".facedrive-partial" in str(a) and (every_time or not flag.exists()):
                        flag.touch()
                        os.kill(os.getpid(), signal.SIGKILL)  # the temporary complete, the lock held
                    return real(a, b)
                return move

            os.replace, os.rename = die_before(real_replace), die_before(real_rename)

    return KillBeforePublishing()


@pytest.mark.slow  # a LocalCluster of worker processes, a killed worker restarted: 5 to 7 s idle, 15 to 25 s loaded
@pytest.mark.parametrize("every_time", [False, True])
def test_a_dask_worker_killed_mid_batch_is_retried_or_its_row_named_and_the_rerun_leaves_nothing(
        animate_case, capsys, every_time):
    """SIGKILL of one worker process while it writes: Dask retries the task on its restarted
    worker and the batch completes, or (the worker dies every time) the row is reported
    failed by name with exit 1 and the other row is written; a rerun completes and no
    temporary or lock of the killed worker is left."""
    pytest.importorskip("distributed")
    import dask
    from distributed import Client, LocalCluster

    folder, out = animate_case["dir"], animate_case["dir"] / "out"
    rows = [{"take": "take.trc", "mesh": "grid.obj", "map": "map.json", "output": name, "stabilise": False,
             "align": False, "retarget": "off"} for name in ("a.npz", "b.raw")]
    manifest = folder / "manifest.json"
    manifest.write_text(json.dumps({"takes": rows}))
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), \
            LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        client.register_plugin(_kill_worker_before_publishing(str(folder), every_time))
        batch = run_python("import sys; from facedrive.cli import main; sys.exit(main(sys.argv[1:]))", "batch",
                           str(manifest), "-o", str(out), "--scheduler", cluster.scheduler_address, timeout=120)
        code, err = batch.returncode, batch.stderr
    assert "Traceback" not in err, err
    if every_time:
        assert code == 1, err  # a lost worker is not bad input
        failed = [line for line in err.splitlines() if line.startswith("facedrive: error: take ")]
        assert len(failed) == 2 and all("take.trc" in line and "lost" in line for line in failed), err
        assert _ours(out), "the killed worker's temporaries are there to be cleaned"
    else:
        assert code == 0, err
        assert sorted(p.name for p in out.iterdir()) == ["a.npz", "b.raw"]
    code, _, err = run_cli(capsys, "batch", manifest, "-o", out, "--workers", "1")
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["a.npz", "b.raw"]  # nothing of the killed worker's left
