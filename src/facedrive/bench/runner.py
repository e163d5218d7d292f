"""Running experiments by name: each writes its files and its Markdown section.

Imports the experiments and the report; neither imports this module, so there is no cycle.
"""

from __future__ import annotations

import importlib
import time
from pathlib import Path

from ..errors import FaceDriveError, one_of
from ..files import atomic_write
from .config import EXPERIMENTS, BenchConfig, ExperimentResult
from .report import experiment_markdown

__all__ = ["run_named", "run_experiments"]


def run_named(name: str, config: BenchConfig) -> ExperimentResult:
    """Run one experiment, write its files and its ``<name>.md`` section; see :data:`EXPERIMENTS`."""
    one_of(name, EXPERIMENTS, "experiment")
    module = importlib.import_module(f".{EXPERIMENTS[name]}", __package__)
    _ensure_folder(config.out)
    start = time.perf_counter()
    result = module.run(config)
    result.seconds = time.perf_counter() - start
    path = config.out / f"{name.replace('-', '_')}.md"
    text = experiment_markdown(result, config)
    atomic_write(path, lambda tmp: tmp.write_text(text))
    return result


def run_experiments(names, config: BenchConfig) -> list[ExperimentResult]:
    """Run experiments by name, in order, each writing its files into ``config.out``.

    Parameters
    ----------
    names : sequence of str
        Names from :data:`EXPERIMENTS`.
    config : BenchConfig

    Returns
    -------
    list of ExperimentResult
    """
    return [run_named(name, config) for name in names]


def _ensure_folder(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise FaceDriveError(f"-o {out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FaceDriveError(f"-o {out}: cannot create the folder ({exc.strerror})") from None
