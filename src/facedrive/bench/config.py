"""What a benchmark run is: its size level and where it writes, and what an experiment returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError

__all__ = ["EXPERIMENTS", "SIZES", "BenchConfig", "ExperimentResult"]


#: Experiment names, in the order ``facedrive bench all`` runs them, and their modules.
EXPERIMENTS: dict[str, str] = {
    "beta": "beta",
    "selection": "selection",
    "extra-labels": "extra_labels",
    "compare": "compare",
}


#: Size levels: the paper's sizes, a few-minute CI run, and a seconds-long test run.
SIZES = ("full", "quick", "tiny")


@dataclass(frozen=True)
class BenchConfig:
    """Where and how big a benchmark run is.

    Parameters
    ----------
    out : str or Path
        Output folder (created if missing).
    seed : int
        Base seed of the pairs and the random feature vertices.
    quick : bool
        CI sizes: a few minutes for ``all`` on two cores.
    tiny : bool
        Test sizes: the sparse face, one pair, seconds (overrides ``quick``).
    pairs : int, optional
        Number of face pairs for every experiment, replacing the size level's counts.
    progress : bool
        Show progress bars on stderr.
    pictures : bool
        Render the comparison pictures (the slowest part of a quick run).
    data : str or Path, optional
        A folder with ``ict-facekit/`` (all 80 identities) and ``makehuman/`` (a second
        head) for the planned-layout comparison; without it the bundled ICT subset only.

    Examples
    --------
    >>> BenchConfig(out="bench-out", quick=True).size
    'quick'
    """

    out: Path
    seed: int = 0
    quick: bool = False
    tiny: bool = False
    pairs: int | None = None
    progress: bool = True
    pictures: bool = True
    data: Path | None = None

    def __post_init__(self):
        object.__setattr__(self, "out", Path(self.out))
        if self.data is not None:
            object.__setattr__(self, "data", Path(self.data))
            if not self.data.is_dir():
                raise FaceDriveError(f"--data {self.data}: not a folder")
        for name in ("seed", "pairs"):
            value = getattr(self, name)
            if value is None and name == "pairs":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise FaceDriveError(f"--{name}: expected an integer, got {value!r}")
        if self.seed < 0:
            raise FaceDriveError(f"--seed: must be >= 0, got {self.seed}")
        if self.pairs is not None and self.pairs < 1:
            raise FaceDriveError(f"--pairs: must be >= 1, got {self.pairs}")

    @property
    def size(self) -> str:
        """``"tiny"``, ``"quick"`` or ``"full"``."""
        return "tiny" if self.tiny else "quick" if self.quick else "full"

    def sizes(self, table: dict) -> dict:
        """This run's entry of a per-size table, with ``pairs`` replaced by ``--pairs``."""
        chosen = dict(table[self.size])
        if self.pairs is not None:
            for key in [k for k in chosen if k == "pairs" or k.endswith("_pairs")]:
                chosen[key] = self.pairs
        return chosen


@dataclass
class ExperimentResult:
    """What one experiment measured and wrote.

    Attributes
    ----------
    name, title : str
    sizes : dict
        The sizes it ran with (pairs, counts, ...), for the report.
    tables : dict
        CSV file name -> list of row dicts, as written.
    figures : list of str
        PNG file names written into the output folder, in the order the Markdown shows them.
    markdown : str
        The experiment's report section (Markdown; images linked by bare file name).
    verdicts : list of Verdict
        The paper's claims this experiment tests, decided from the numbers.
    summary : dict
        Headline numbers for the report's overview.
    seconds : float
        Wall time of the experiment.
    """

    name: str
    title: str
    sizes: dict
    tables: dict = field(default_factory=dict)
    figures: list = field(default_factory=list)
    markdown: str = ""
    verdicts: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    seconds: float = 0.0
