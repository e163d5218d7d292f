"""Writing files and folders so that nothing is ever half-written, lost, or written elsewhere.

Every file facedrive writes goes through :func:`atomic_write` (or :class:`AtomicFile`, for
writers that stream) and every folder it replaces as a whole (a sequence of frame files)
through :func:`atomic_folder`:

* the new content is built in a temporary sibling and renamed into place only once it is
  complete, so a failure, an interrupt or a ``kill -9`` leaves the old output (or none),
  never a truncated one. Temporaries are named after their target, their kind, and the
  host and process that own them: ``.NAME.facedrive-partial.HOST.PID.XXXXXXXX[.suffix]``
  for a file, ``.NAME.facedrive-staging|new|old.HOST.PID.XXXXXXXX`` for a folder. They are
  created in the output's own folder with ``O_CREAT | O_EXCL | O_NOFOLLOW`` (a folder with
  ``mkdir``), so a link planted at their name is never followed;
* a folder is replaced in three renames: the complete new folder is first marked
  ``...facedrive-new...``, only then is the old one moved aside to ``...facedrive-old...``,
  the new one is renamed into place and the old one deleted. Whatever step a killed writer
  stopped at, the next writer of the same target finds either the old or the new folder
  in place, or puts it back (:func:`recover_folder`), and deletes the leftovers. A swap
  never deletes a file it was not told it may replace;
* one writer at a time: a lock (``fcntl.flock`` on ``.NAME.facedrive-lock``, opened with
  ``O_NOFOLLOW`` and released by the kernel when its process dies; it holds its owner's host
  and process id) turns two processes racing on one target into a clear
  :class:`FaceDriveError` for the second, never a raw ``OSError`` or a mixed result;
* leftovers of killed writers: every write first removes, in the output's folder, the
  temporaries and locks whose owner was a process of this host that is no longer running
  (:func:`remove_leftovers`), and says so on stderr (a warning); nothing else is touched;
* permissions: a replaced file or folder keeps its mode (a 0600 file stays 0600); a new one
  gets the usual mode under the process umask (0666 / 0777 minus the umask);
* confinement: :func:`confined_output` resolves a path that some data names (a manifest
  row's output) inside a given folder, after symlinks, or refuses it.

The lock relies on POSIX ``flock``; the staging and renames are what make a write atomic,
and they rely on ``os.replace`` being atomic within one folder (true on POSIX file systems).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import shutil
import socket
import stat
import warnings
from pathlib import Path

from .errors import FaceDriveError

try:
    import fcntl
except ImportError:  # not POSIX: writes stay atomic, only the race detection is lost
    fcntl = None

__all__ = ["atomic_write", "atomic_folder", "recover_folder", "AtomicFile", "OutputBusy", "confined_output",
           "remove_leftovers", "temporary_folder"]

#: This host as it appears in the names of temporaries and in locks (letters, digits and '-').
HOST = re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname())[:40] or "localhost"
_FILE_KINDS = ("partial",)
_FOLDER_KINDS = ("staging", "new", "old")
# ".NAME.facedrive-KIND.HOST.PID.TOKEN[.suffix]"; NAME may hold dots, HOST does not
_OURS = re.compile(r"\.(?P<name>.+)\.facedrive-(?P<kind>partial|staging|new|old)\.(?P<host>[A-Za-z0-9-]+)"
                   r"\.(?P<pid>[0-9]{1,10})\.(?P<token>[0-9a-f]{8})(?P<suffix>\.[^/]*)?")
_LOCK = re.compile(r"\.(?P<name>.+)\.facedrive-lock")
_LOCK_SUFFIX = ".facedrive-lock"
# what facedrive 0.1 to 0.3 left (mkstemp / mkdtemp names, no owner): cleaned only under the target's own lock
_LEGACY = r"\.{name}\.(?P<kind>{kinds})\.(?P<token>[A-Za-z0-9_]{{8}})(\.[^/]*)?"
_NO_FOLLOW = getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)


class OutputBusy(FaceDriveError):
    """Another process holds the output's lock: it is being written right now."""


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
    bits; a new one gets ``0666`` minus the umask. Temporaries and locks left in the folder
    by writers that were killed are deleted first.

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
    output = AtomicFile(path)
    try:
        write_to(output.tmp)
    except OSError as exc:  # a full disk, a quota, a folder that vanished: name the target, not the temp file
        output.discard()
        raise FaceDriveError(f"{output.path}: cannot write ({exc.strerror or exc})") from None
    except BaseException:
        output.discard()
        raise
    output.commit()


class AtomicFile:
    """One file being written: the target's lock and a fresh temporary beside it.

    ``AtomicFile(path)`` takes the lock of ``path`` (refusing if another process holds it),
    removes what killed writers left in the folder and creates the temporary ``tmp``
    (``O_EXCL | O_NOFOLLOW``, mode 0600 until published). Write it by name or through
    :meth:`open`, then :meth:`commit` (rename into place, keeping the replaced file's mode)
    or :meth:`discard`. Both release the lock. Writers that stream (``facedrive animate``
    to ``.npz``, ``.raw``, USD) hold one for the whole take.

    Parameters
    ----------
    path : str or Path
        The file to create or replace; its folder must exist.
    suffix : str, optional
        The temporary's suffix; default the target's (some writers choose the format by it).

    Raises
    ------
    FaceDriveError
        As :func:`atomic_write`.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.bin"
    >>> output = AtomicFile(target)
    >>> with output.open() as handle:
    ...     _ = handle.write(b"frames")
    >>> output.commit()
    >>> target.read_bytes()
    b'frames'
    """

    def __init__(self, path, *, suffix: str | None = None):
        self.path = Path(path)
        directory = _parent(self.path)
        if self.path.is_dir() and not self.path.is_symlink():
            raise FaceDriveError(f"{self.path}: is a folder; give a file name")
        self._lock = _Lock(self.path)
        self._fd = None
        try:
            remove_leftovers(directory)
            _remove(_target_leftovers(directory, self.path.name, _FILE_KINDS), report=True)
            self._fd, self.tmp = _new_temporary_file(directory, self.path, self.path.suffix if suffix is None else suffix)
        except BaseException:
            self._lock.release()
            raise
        self._handle = None
        self.done = False

    def open(self):
        """The temporary as a binary file object, positioned at its start (closed by commit or discard)."""
        if self._handle is None:
            self._handle = os.fdopen(self._fd, "wb")
            self._fd = None
        return self._handle

    def commit(self) -> None:
        """Rename the complete temporary over the target (its mode kept) and release the lock."""
        if self.done:
            return
        try:
            self._close()
            os.chmod(self.tmp, _mode_for(self.path, 0o666))  # the temporary was made 0600
            os.replace(self.tmp, self.path)
        except OSError as exc:
            self.discard()
            raise FaceDriveError(f"{self.path}: cannot write ({exc.strerror or exc})") from None
        except BaseException:
            self.discard()
            raise
        self.done = True
        self._lock.release()

    def discard(self) -> None:
        """Remove the temporary (the old target, if any, is left as it was) and release the lock."""
        if self.done:
            return
        self.done = True
        with contextlib.suppress(OSError, ValueError):  # a full disk fails the close too: the file goes anyway
            self._close()
        with contextlib.suppress(OSError):
            os.unlink(self.tmp)
        self._lock.release()

    def _close(self) -> None:
        if self._handle is not None:
            handle, self._handle = self._handle, None
            handle.close()
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)


@contextlib.contextmanager
def atomic_folder(path, *, replaceable=None):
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
        The folder to create or replace; its parent must exist.
    replaceable : callable, optional
        ``replaceable(name) -> bool``: which entries of the old folder the new one may
        replace (default: all of them; checking what the old folder holds is then the
        caller's job). An old folder holding anything else when the swap comes is not
        replaced (an error says so), and anything else that appears in it during the swap
        is moved into the new folder, never deleted.

    Yields
    ------
    Path
        The empty staging folder.

    Raises
    ------
    FaceDriveError
        If the parent is missing or not writable (also a full disk), ``path`` is a file,
        the old folder holds entries ``replaceable`` refuses, or another process is writing
        the same folder.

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
    if path.is_symlink():  # the swap would rename the link, not replace what it points to
        raise FaceDriveError(f"{path}: is a symbolic link; give the folder it points to")
    if path.exists() and not path.is_dir():
        raise FaceDriveError(f"{path}: exists and is not a folder")
    replaceable = replaceable or (lambda name: True)
    with _Lock(path):
        _recover(path, report=True)
        remove_leftovers(parent)
        staging = _new_temporary_folder(parent, path, "staging")
        try:
            try:
                yield staging
            except OSError as exc:
                raise FaceDriveError(f"{path}: cannot write ({exc.strerror or exc})") from None
            foreign = _foreign_entries(path, replaceable)
            if foreign:
                raise FaceDriveError(f"{path}: holds {foreign[0]}, which is not an output this write replaces; "
                                     f"the folder was left as it was")
            try:
                os.chmod(staging, _mode_for(path, 0o777))  # made 0700
                complete = _temporary_name(parent, path, "new", staging.name.rsplit(".", 1)[-1])
                os.rename(staging, complete)  # from here on the new folder counts as complete
                staging = complete
                if path.exists():
                    retired = _temporary_name(parent, path, "old", staging.name.rsplit(".", 1)[-1])
                    os.rename(path, retired)
                    os.rename(complete, path)
                    _retire(retired, path, replaceable)
                else:
                    os.rename(complete, path)
            except OSError as exc:
                raise FaceDriveError(f"{path}: cannot write ({exc.strerror or exc})") from None
        except BaseException:
            if staging.exists():
                shutil.rmtree(staging, ignore_errors=True)
            raise


def recover_folder(path) -> None:
    """Put back a folder whose replacement by :func:`atomic_folder` was killed, and clean up.

    If ``path`` is missing but a completed new version (``...facedrive-new...``) is there,
    it is moved into place; else an old version moved aside (``...facedrive-old...``) is
    restored. Then every staging, new and old leftover of ``path`` is deleted. Nothing
    happens while another process is writing ``path`` (a :class:`FaceDriveError` says so).

    Parameters
    ----------
    path : str or Path

    Examples
    --------
    >>> import os, tempfile, pathlib
    >>> parent = pathlib.Path(tempfile.mkdtemp())
    >>> (parent / ".seq.old.k2j4h5g6").mkdir()  # what a kill between two renames left (facedrive 0.3)
    >>> recover_folder(parent / "seq")
    >>> sorted(p.name for p in parent.iterdir())
    ['seq']
    """
    path = Path(path)
    _parent(path)
    with _Lock(path):
        _recover(path)


def temporary_folder(parent, target) -> Path:
    """A new, empty staging folder for ``target`` in ``parent``, named as :func:`atomic_folder` names its own.

    For writers that assemble a folder of their own beside their output (the USD writer's
    value clips): a killed writer's staging folder is then recognised and removed by the
    next write in ``parent``.

    Parameters
    ----------
    parent : str or Path
        An existing folder.
    target : str
        The name the folder will have once complete.

    Returns
    -------
    Path

    Examples
    --------
    >>> import tempfile, pathlib
    >>> staging = temporary_folder(tempfile.mkdtemp(), "take.usdc.clips")
    >>> staging.name.startswith(".take.usdc.clips.facedrive-staging.")
    True
    """
    parent = Path(parent)
    return _new_temporary_folder(parent, parent / target, "staging")


def remove_leftovers(folder) -> list[Path]:
    """Remove what facedrive writers that were killed left in ``folder``; say so on stderr.

    Only facedrive's own temporaries and locks (named ``.NAME.facedrive-KIND.HOST.PID.*``
    and ``.NAME.facedrive-lock``) are considered, and only those whose owner was a process of
    this host that is no longer running (a lock: that nobody holds). A folder left mid-swap
    is put back first (:func:`recover_folder`). Nothing else is touched: not another host's
    files, not a live process's, not a look-alike name.

    Parameters
    ----------
    folder : str or Path

    Returns
    -------
    list of Path
        What was removed (each also reported as a warning).

    Examples
    --------
    >>> import subprocess, sys, tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
    ...                       capture_output=True, text=True).stdout.strip()
    >>> _ = (folder / f".take.npz.facedrive-partial.{HOST}.{gone}.0123abcd.npz").write_bytes(b"half")
    >>> import warnings
    >>> with warnings.catch_warnings(record=True):
    ...     [p.name[:25] for p in remove_leftovers(folder)]
    ['.take.npz.facedrive-parti']
    """
    folder = Path(folder)
    removed: list[Path] = []
    try:
        with os.scandir(folder) as entries:
            names = sorted(entry.name for entry in entries if ".facedrive-" in entry.name)
    except OSError:
        return removed
    folder_targets = set()
    for name in names:
        match = _OURS.fullmatch(name)
        if match is None or match["host"] != HOST or _alive(int(match["pid"])):
            continue
        if match["kind"] in _FOLDER_KINDS:
            folder_targets.add(match["name"])
            continue
        with contextlib.suppress(OSError):
            entry = folder / name
            if entry.is_dir() and not entry.is_symlink():
                continue  # a file kind that is a folder: not facedrive's
            os.unlink(entry)
            removed.append(entry)
            _report(entry, f"left by process {match['pid']}, no longer running")
    for target in sorted(folder_targets):
        try:
            with _Lock(folder / target, report=False):
                before = [folder / n for n in names if n.startswith(f".{target}.facedrive-")]
                _recover(folder / target, report=True)
                removed += [p for p in before if not os.path.lexists(p)]
        except FaceDriveError:
            continue  # another writer holds it: its leftovers are its own business
    for name in names:
        match = _LOCK.fullmatch(name)
        if match is not None and _remove_stale_lock(folder / name):
            removed.append(folder / name)
    return removed


def confined_output(outdir, value, *, what: str) -> Path:
    """The path ``value`` names inside ``outdir``, after symlinks, or a refusal naming ``what``.

    For paths that data (a manifest row, a file name in an archive) asks a command to
    write inside a folder it was given. ``value`` must be relative, must not climb out of
    ``outdir`` (``..``) or lead out of it through a symlinked subfolder, and must not itself
    be a symlink. Subfolders that do not exist yet are fine (they will be created inside).

    Parameters
    ----------
    outdir : str or Path
        The folder every output must stay in (it need not exist yet).
    value : str or Path
        The path as the data gives it.
    what : str
        Names the value in the error, e.g. ``"manifest.json: take 3: output"``.

    Returns
    -------
    Path
        The absolute path, with ``outdir``'s symlinks resolved.

    Raises
    ------
    FaceDriveError
        If the path is empty, absolute, or resolves outside ``outdir`` or onto a symlink.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp())
    >>> confined_output(out, "day1/t001.npz", what="output").relative_to(out.resolve()).as_posix()
    'day1/t001.npz'
    >>> confined_output(out, "../t001.npz", what="output")
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: output '../t001.npz': leads outside the output folder ...
    """
    text = str(value)
    label = f"{what} {text!r}"
    if not text.strip() or "\0" in text:
        raise FaceDriveError(f"{label}: not a usable file name")
    relative = Path(text)
    if relative.is_absolute() or text.startswith("~"):
        raise FaceDriveError(f"{label}: must be relative to the output folder {outdir}, not an absolute path")
    if relative.name in ("", ".", ".."):
        raise FaceDriveError(f"{label}: names a folder, not an output inside {outdir}")
    root = Path(outdir).resolve()
    parent = (root / relative).parent.resolve()  # every symlink on the way followed
    if parent != root and root not in parent.parents:
        raise FaceDriveError(f"{label}: leads outside the output folder {outdir} (to {parent}); refusing to write there")
    target = parent / relative.name
    if target.is_symlink():
        raise FaceDriveError(f"{label}: is a symbolic link in the output folder {outdir}; refusing to write through it")
    return target


# ----------------------------------------------------------------------------- internals


def _parent(path: Path) -> Path:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise FaceDriveError(f"{path}: output folder {parent} does not exist")
    return parent


def _temporary_name(parent: Path, target: Path, kind: str, token: str, suffix: str = "") -> Path:
    return parent / f".{target.name}.facedrive-{kind}.{HOST}.{os.getpid()}.{token}{suffix}"


def _new_temporary_file(parent: Path, target: Path, suffix: str) -> tuple[int, Path]:
    for _ in range(100):
        tmp = _temporary_name(parent, target, "partial", secrets.token_hex(4), suffix)
        try:
            return os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL | _NO_FOLLOW, 0o600), tmp
        except FileExistsError:
            continue
        except OSError as exc:
            raise FaceDriveError(f"{target}: cannot write in {parent} ({exc.strerror})") from None
    raise FaceDriveError(f"{target}: cannot create a temporary file in {parent}")


def _new_temporary_folder(parent: Path, target: Path, kind: str) -> Path:
    for _ in range(100):
        tmp = _temporary_name(parent, target, kind, secrets.token_hex(4))
        try:
            os.mkdir(tmp, 0o700)  # mkdir never follows a link at its name
            return tmp
        except FileExistsError:
            continue
        except OSError as exc:
            raise FaceDriveError(f"{target}: cannot write in {parent} ({exc.strerror})") from None
    raise FaceDriveError(f"{target}: cannot create a staging folder in {parent}")


def _alive(pid: int) -> bool:
    """Whether process ``pid`` of this host exists (a pid we cannot signal exists too)."""
    if pid <= 0:
        return True  # not a real owner: leave it alone
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def _report(entry: Path, why: str) -> None:
    warnings.warn(f"{entry.parent}: removed {entry.name} ({why})", stacklevel=3)


def _leftovers(parent: Path, name: str, kinds: tuple[str, ...]) -> dict[str, list[Path]]:
    """Every leftover of target ``name`` by kind: ours (any owner) and facedrive 0.1-0.3's unowned ones."""
    prefix = f".{name}."
    found: dict[str, list[Path]] = {kind: [] for kind in kinds}
    legacy = re.compile(_LEGACY.format(name=re.escape(name), kinds="|".join(kinds)))
    try:
        # scandir and a prefix test: cheap even when a folder of thousands of frames is scanned per file
        with os.scandir(parent) as entries:
            names = sorted(entry.name for entry in entries if entry.name.startswith(prefix))
    except OSError:
        return found
    for entry_name in names:
        ours = _OURS.fullmatch(entry_name)
        if ours is not None and ours["name"] == name and ours["kind"] in kinds:
            found[ours["kind"]].append(parent / entry_name)
            continue
        match = legacy.fullmatch(entry_name)
        if match:
            found[match.group("kind")].append(parent / entry_name)
    return found


def _target_leftovers(parent: Path, name: str, kinds: tuple[str, ...]) -> list[Path]:
    return [p for entries in _leftovers(parent, name, kinds).values() for p in entries]


def _remove(entries, report: bool = False) -> None:
    for entry in entries:
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                entry.unlink()
        if report:
            _report(entry, "left by an earlier write of the same output that did not finish")


def _recover(path: Path, report: bool = False) -> None:
    """Under the lock: every leftover belongs to a dead writer. Restore, then delete them."""
    parent = _parent(path)
    found = _leftovers(parent, path.name, _FOLDER_KINDS)
    if not path.exists() and not path.is_symlink():
        # a complete new folder wins over the old one; a staging folder is never complete
        for candidate in found["new"] + found["old"]:
            if candidate.is_dir() and not candidate.is_symlink():
                inner = candidate / path.name  # the layout of facedrive 0.1: .NAME.old.*/NAME
                legacy = [p.name for p in candidate.iterdir()] == [path.name] and inner.is_dir()
                os.rename(inner if legacy else candidate, path)
                if report:
                    _report(candidate, f"a killed replacement of {path.name}: put back as {path.name}")
                break
    _remove([p for kind in _FOLDER_KINDS for p in found[kind] if os.path.lexists(p)], report=report)


def _foreign_entries(path: Path, replaceable) -> list[str]:
    try:
        return sorted(name for name in os.listdir(path) if not replaceable(name))
    except FileNotFoundError:
        return []


def _retire(retired: Path, path: Path, replaceable) -> None:
    """Delete the old folder a swap moved aside; what appeared in it meanwhile and is not replaceable moves on."""
    for name in _foreign_entries(retired, replaceable):
        destination = path / name
        if os.path.lexists(destination):
            warnings.warn(f"{path}: {name} appeared in the old folder during the swap; kept in {retired}",
                          stacklevel=3)
            return  # the old folder stays, with it
        os.rename(retired / name, destination)
    shutil.rmtree(retired, ignore_errors=True)


class _Lock:
    """Hold ``.NAME.facedrive-lock`` beside ``path`` until :meth:`release`; refuse if another process holds it."""

    def __init__(self, path: Path, report: bool = True):
        self.path, self._fd = path, None
        if fcntl is None:
            return
        lock_path = self.lock_path = _parent(path) / f".{path.name}{_LOCK_SUFFIX}"
        while True:
            try:
                fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | _NO_FOLLOW, 0o666)
            except OSError as exc:
                if exc.errno in (errno.ELOOP, errno.EISDIR):
                    kind = "a symbolic link" if exc.errno == errno.ELOOP else "a folder"
                    raise FaceDriveError(f"{path}: its lock {lock_path} is {kind} (not facedrive's); "
                                         f"remove it") from None
                raise FaceDriveError(f"{path}: cannot write in {lock_path.parent} ({exc.strerror})") from None
            info = os.fstat(fd)
            if info.st_nlink == 0:  # its writer finished and unlinked it between our open and now: open afresh
                os.close(fd)
                continue
            if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
                os.close(fd)
                raise FaceDriveError(f"{path}: its lock {lock_path} is not a plain file of its own (a hard link or "
                                     f"a special file, not facedrive's); remove it")
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise OutputBusy(
                        f"{path}: another process is writing it right now; wait for it to finish"
                    ) from None
                raise FaceDriveError(f"{path}: cannot lock {lock_path} ({exc.strerror})") from None
            # a finishing writer unlinks its lock file: make sure the one we hold is still the one there
            try:
                same = os.stat(lock_path, follow_symlinks=False).st_ino == info.st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        self._fd = fd
        with contextlib.suppress(OSError):  # the owner, for people and for remove_leftovers
            os.ftruncate(fd, 0)
            os.write(fd, f"{HOST} {os.getpid()}\n".encode())

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.lock_path)
        os.close(fd)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _remove_stale_lock(lock_path: Path) -> bool:
    """Remove a lock nobody holds whose owner was a process of this host that is gone."""
    if fcntl is None:
        return False
    try:
        fd = os.open(lock_path, os.O_RDONLY | _NO_FOLLOW | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return False
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode) or info.st_size > 200:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False  # held: its writer is alive
        owner = os.read(fd, 200).decode("ascii", "replace").split()
        if len(owner) != 2 or owner[0] != HOST or not owner[1].isdigit() or _alive(int(owner[1])):
            return False
        if os.stat(lock_path, follow_symlinks=False).st_ino != info.st_ino:
            return False
        os.unlink(lock_path)
        _report(lock_path, f"the lock of process {owner[1]}, no longer running")
        return True
    except OSError:
        return False
    finally:
        os.close(fd)


def _mode_for(path: Path, default: int) -> int:
    """The mode of the file or folder being replaced, else ``default`` under the umask."""
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        info = None
    if info is None or stat.S_ISLNK(info.st_mode):  # a link is replaced, not written through: a new file
        return default & ~_umask()
    return stat.S_IMODE(info.st_mode)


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
