"""Progress bars for long work, on stderr (results go to stdout)."""

from __future__ import annotations

__all__ = ["stderr_progress"]


def stderr_progress(description: str = "{task.description}", *, transient: bool = True, disable: bool = False):
    """A ``rich.progress.Progress`` writing to stderr: description, bar, count or percentage, time.

    Parameters
    ----------
    description : str
        The text column (``"{task.description}"`` shows each task's own description).
    transient : bool
        Remove the bar when done (the command then prints its own summary).
    disable : bool
        Show nothing (``--quiet``); the calls still work.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    console = Console(stderr=True)
    # off a terminal a bar shows nothing but would leave a blank line behind: a failing command's stderr must be
    # its one error line
    return Progress(TextColumn(description), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TimeRemainingColumn(), console=console, transient=transient,
                    disable=disable or not console.is_terminal)
