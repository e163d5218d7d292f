"""Writing files and folders so that nothing is ever half-written or lost.

Every file facedrive writes goes through :func:`atomic_write` and every folder it replaces
as a whole (a sequence of frame files) through :func:`atomic_folder`:

* the new content is built in a temporary sibling (``.NAME.partial.*`` for a file,
  ``.NAME.staging.*`` for a folder) and renamed into place only once it is complete, so a
  failure, an interrupt or a ``kill -9`` leaves the old output (or none), never a truncated
  one;
* a folder is replaced in three renames: the complete new folder is first marked
  ``.NAME.new.*``, only then is the old one moved aside to ``.NAME.old.*``, the new one is
  renamed into place and the old one deleted. Whatever step a killed writer stopped at, the
  next writer of the same target finds either the old or the new folder in place, or puts
  it back (:func:`recover_folder`), and deletes the leftovers;
* one writer at a time: a lock (``fcntl.flock`` on ``.NAME.lock``, released by the kernel
  when its process dies) turns two processes racing on one target into a clear
  :class:`FaceDriveError` for the second, never a raw ``OSError`` or a mixed result;
* permissions: a replaced file or folder keeps its mode (a 0600 file stays 0600); a new one
  gets the usual mode under the process umask (0666 / 0777 minus the umask).

The lock relies on POSIX ``flock``; the staging and renames are what make a write atomic,
and they rely on ``os.replace`` being atomic within one folder (true on POSIX file systems).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import stat
import tempfile
from pathlib import Path

from .errors import FaceDriveError

try:
    import fcntl
except ImportError:  # not POSIX: writes stay atomic, only the race detection is lost
    fcntl = None

__all__ = ["atomic_write", "atomic_folder", "recover_folder"]


def atomic_write(path, write_to) -> None:
    """Write a file through a temporary sibling and rename it into place.

    Parameters
    ----------
    path : str or Path
        The file to create or replace. Its folder must exist.
    write_to : callable
        ``write_to(tmp_path)`` writes the whole content to ``tmp_path``.

    The target appears only when ``write_to`` succeeded, so a failure never leaves a
    half-written file and never clobbers the old one. A replaced file keeps its permission
    bits; a new one gets ``0666`` minus the umask. Temporaries left by a writer of the same
    file that was killed are deleted.

    Raises
    ------
    FaceDriveError
        If the folder does not exist or cannot be written (also a full disk), ``path`` is a
        folder, or another process is writing the same file at this moment.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> atomic_write(target, lambda tmp: tmp.write_text("hello"))
    >>> target.read_text()
    'hello'
    """
    path = Path(path)
    directory = _parent(path)
    if path.is_dir():
        raise FaceDriveError(f"{path}: is a folder; give a file name")
    with _exclusive(path):
        _remove_leftovers(directory, path.name, ("partial",))
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.partial.", suffix=path.suffix, dir=directory)
        except OSError as exc:
            raise FaceDriveError(f"{path}: cannot write in {directory} ({exc.strerror})") from None
        os.close(fd)
        try:
            write_to(Path(tmp))
            os.chmod(tmp, _mode_for(path, 0o666))  # mkstemp makes 0600
            os.replace(tmp, path)
        except OSError as exc:  # a full disk, a quota, a folder that vanished: name the target, not the temp file
            Path(tmp).unlink(missing_ok=True)
            raise FaceDriveError(f"{path}: cannot write ({exc.strerror or exc})") from None
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


@contextlib.contextmanager
def atomic_folder(path):
    """Build a folder's new content in a staging sibling, then swap it into place.

    Use as ``with atomic_folder(folder) as staging:`` and write every file into
    ``staging``; when the block ends without an exception the staging folder replaces
    ``folder`` (created if absent). On an exception, ``folder`` is left as it was and the
    staging folder is deleted. A writer killed at any point leaves ``folder`` either old or
    new (or restorable): the next ``atomic_folder`` (or :func:`recover_folder`) on the same
    path puts it back and deletes the leftovers.

    Parameters
    ----------
    path : str or Path
        The folder to create or replace; its parent must exist. Checking what the old
        folder holds (that replacing it loses nothing) is the caller's job.

    Yields
    ------
    Path
        The empty staging folder.

    Raises
    ------
    FaceDriveError
        If the parent is missing or not writable, ``path`` is a file, or another process
        is writing the same folder.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp()) / "seq"
    >>> with atomic_folder(folder) as staging:
    ...     _ = (staging / "frame_00000.obj").write_text("v 0 0 0\\n")
    >>> sorted(p.name for p in folder.iterdir())
    ['frame_00000.obj']
    """
    path = Path(path)
    parent = _parent(path)
    if path.exists() and not path.is_dir():
        raise FaceDriveError(f"{path}: exists and is not a folder")
    with _exclusive(path):
        _recover(path)
        try:
            staging = Path(tempfile.mkdtemp(prefix=f".{path.name}.staging.", dir=parent))
        except OSError as exc:
            raise FaceDriveError(f"{path}: cannot write in {parent} ({exc.strerror})") from None
        try:
            try:
                yield staging
            except OSError as exc:
                raise FaceDriveError(f"{path}: cannot write ({exc.strerror or exc})") from None
            os.chmod(staging, _mode_for(path, 0o777))  # mkdtemp makes 0700
            token = staging.name.rsplit(".", 1)[-1]
            complete = parent / f".{path.name}.new.{token}"
            os.rename(staging, complete)  # from here on the new folder counts as complete
            staging = complete
            if path.exists():
                retired = parent / f".{path.name}.old.{token}"
                os.rename(path, retired)
                os.rename(complete, path)
                shutil.rmtree(retired, ignore_errors=True)
            else:
                os.rename(complete, path)
        except BaseException:
            if staging.exists():
                shutil.rmtree(staging, ignore_errors=True)
            raise


def recover_folder(path) -> None:
    """Put back a folder whose replacement by :func:`atomic_folder` was killed, and clean up.

    If ``path`` is missing but a completed new version (``.NAME.new.*``) is there, it is
    moved into place; else an old version moved aside (``.NAME.old.*``) is restored.
    Then every staging, new and old leftover of ``path`` is deleted. Nothing happens while
    another process is writing ``path`` (a :class:`FaceDriveError` says so).

    Parameters
    ----------
    path : str or Path

    Examples
    --------
    >>> import tempfile, pathlib
    >>> parent = pathlib.Path(tempfile.mkdtemp())
    >>> (parent / ".seq.old.k2j4h5g6").mkdir()  # what a kill between two renames leaves
    >>> recover_folder(parent / "seq")
    >>> sorted(p.name for p in parent.iterdir())
    ['seq']
    """
    path = Path(path)
    _parent(path)
    with _exclusive(path):
        _recover(path)


# ----------------------------------------------------------------------------- internals

# mkdtemp / mkstemp names: ".NAME.<kind>.<8 characters>[suffix]"
_LEFTOVER = r"\.{name}\.(?P<kind>{kinds})\.(?P<token>[A-Za-z0-9_]{{8}})(\.[^/]*)?"


def _parent(path: Path) -> Path:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise FaceDriveError(f"{path}: output folder {parent} does not exist")
    return parent


def _leftovers(parent: Path, name: str, kinds: tuple[str, ...]) -> dict[str, list[Path]]:
    pattern = re.compile(_LEFTOVER.format(name=re.escape(name), kinds="|".join(kinds)))
    prefix = f".{name}."
    found: dict[str, list[Path]] = {kind: [] for kind in kinds}
    try:
        # scandir and a prefix test: cheap even when a folder of thousands of frames is scanned per file
        with os.scandir(parent) as entries:
            names = sorted(entry.name for entry in entries if entry.name.startswith(prefix))
    except OSError:
        return found
    for entry_name in names:
        match = pattern.fullmatch(entry_name)
        if match:
            found[match.group("kind")].append(parent / entry_name)
    return found


def _remove_leftovers(parent: Path, name: str, kinds: tuple[str, ...]) -> None:
    for entries in _leftovers(parent, name, kinds).values():
        for entry in entries:
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)


def _recover(path: Path) -> None:
    """Under the lock: every leftover belongs to a dead writer. Restore, then delete them."""
    parent = _parent(path)
    found = _leftovers(parent, path.name, ("staging", "new", "old"))
    if not path.exists():
        # a complete new folder wins over the old one; a staging folder is never complete
        for candidate in found["new"] + found["old"]:
            if candidate.is_dir() and not candidate.is_symlink():
                inner = candidate / path.name  # the layout of facedrive 0.1: .NAME.old.*/NAME
                legacy = [p.name for p in candidate.iterdir()] == [path.name] and inner.is_dir()
                os.rename(inner if legacy else candidate, path)
                break
    _remove_leftovers(parent, path.name, ("staging", "new", "old"))


@contextlib.contextmanager
def _exclusive(path: Path):
    """Hold ``.NAME.lock`` beside ``path`` for the duration; refuse if another process holds it."""
    if fcntl is None:
        yield
        return
    lock_path = _parent(path) / f".{path.name}.lock"
    while True:
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise FaceDriveError(f"{path}: cannot write in {lock_path.parent} ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise FaceDriveError(
                    f"{path}: another process is writing it right now; wait for it to finish"
                ) from None
            raise FaceDriveError(f"{path}: cannot lock {lock_path} ({exc.strerror})") from None
        # a finishing writer unlinks its lock file: make sure the one we hold is still the one there
        try:
            same = os.stat(lock_path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock_path)
        os.close(fd)


def _mode_for(path: Path, default: int) -> int:
    """The mode of the file or folder being replaced, else ``default`` under the umask."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        return default & ~_umask()


def _umask() -> int:
    # Linux reports the umask in /proc without changing it (os.umask is the only portable
    # way to read it, and it briefly changes the process-wide mask)
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
