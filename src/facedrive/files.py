"""Writing files so that nothing is ever half-written or lost.

Every file facedrive writes goes through :func:`atomic_write`: the content is written to a
temporary sibling and renamed over the target only once it is complete, so a failure or
an interrupt leaves the old file (or no file) in place, never a truncated one.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import FaceDriveError

__all__ = ["atomic_write"]


def atomic_write(path, write_to) -> None:
    """Write a file through a temporary sibling and rename it into place.

    Parameters
    ----------
    path : str or Path
        The file to create or replace. Its folder must exist.
    write_to : callable
        ``write_to(tmp_path)`` writes the whole content to ``tmp_path``.

    The target appears only when ``write_to`` succeeded, so a failure never leaves a
    half-written file and never clobbers the old one.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> atomic_write(target, lambda tmp: tmp.write_text("hello"))
    >>> target.read_text()
    'hello'
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.exists():
        raise FaceDriveError(f"{path}: output folder {directory} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=directory)
    os.close(fd)
    try:
        write_to(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
