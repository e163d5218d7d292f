"""What every experiment shares: configuration, seeded data, driving, files, plots, progress.

Seeds. Pair ``i`` of a run is ``sample_pair(model, seed + i)`` at every resolution: the
resolutions share the model's identity and expression coefficients, so pair ``i`` is the
same person with the same expression on the sparse, mediate, dense and full face. Random
feature vertices are drawn with :func:`child_seed` of the run's seed and of keys naming
the experiment, the pair and the draw, so no two draws share a stream and a rerun gives
the same numbers.

Units. The ICT-FaceKit head is in centimetres; every RMS here is in cm.
"""

from __future__ import annotations

import csv
import importlib
import inspect
import io
import time
import zlib
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError
from ..export.render import new_figure  # the one figure factory, shared with the renders
from ..files import atomic_write

__all__ = [
    "EXPERIMENTS",
    "SIZES",
    "BenchConfig",
    "ExperimentResult",
    "MethodSpec",
    "PAPER_MEAN_RMS",
    "PAPER_TO_OURS",
    "child_seed",
    "face_pairs",
    "sslpa_defaults",
    "sslpa_configuration",
    "sslpa_methods",
    "drive_rms",
    "write_csv",
    "new_figure",
    "save_figure",
    "markdown_table",
    "summarise",
    "method_colour",
    "progress_bar",
    "run_named",
]

#: Experiment names, in the order ``facedrive bench all`` runs them, and their modules.
EXPERIMENTS: dict[str, str] = {
    "beta": "beta",
    "selection": "selection",
    "extra-labels": "extra_labels",
    "compare": "compare",
}

#: Size levels: the paper's sizes, a few-minute CI run, and a seconds-long test run.
SIZES = ("full", "quick", "tiny")

#: The paper's mean RMS on 50 dense pairs with 320 feature vertices (fig. 20), its units.
PAPER_MEAN_RMS: dict[str, float] = {"RBF": 1.6630, "Laplacian": 1.1567, "LLE patch": 1.1540, "LTS patch": 1.0783}

#: The paper's method names and the drivers here that implement them.
PAPER_TO_OURS: dict[str, str] = {"RBF": "rbf", "Laplacian": "laplacian", "LLE patch": "sslpa-lle",
                                 "LTS patch": "sslpa-ltsa"}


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

    def __post_init__(self):
        object.__setattr__(self, "out", Path(self.out))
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


def run_named(name: str, config: BenchConfig) -> ExperimentResult:
    """Run one experiment, write its files and its ``<name>.md`` section; see :data:`EXPERIMENTS`."""
    if name not in EXPERIMENTS:
        raise FaceDriveError(f"experiment: unknown '{name}'; choose one of {', '.join(EXPERIMENTS)} or all")
    module = importlib.import_module(f".{EXPERIMENTS[name]}", __package__)
    _ensure_folder(config.out)
    start = time.perf_counter()
    result = module.run(config)
    result.seconds = time.perf_counter() - start
    from .report import experiment_markdown

    path = config.out / f"{name.replace('-', '_')}.md"
    text = experiment_markdown(result, config)
    atomic_write(path, lambda tmp: tmp.write_text(text))
    return result


def _ensure_folder(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise FaceDriveError(f"-o {out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FaceDriveError(f"-o {out}: cannot create the folder ({exc.strerror})") from None


# ----------------------------------------------------------------------------- seeds and data


def child_seed(seed: int, *keys) -> int:
    """A seed for one random draw, derived from the run's seed and naming keys.

    Parameters
    ----------
    seed : int
    *keys : int or str
        E.g. the experiment's name, the pair's index, the draw's index.

    Returns
    -------
    int
        In ``0 .. 2**32 - 1``.

    Examples
    --------
    >>> child_seed(0, "compare", 3) == child_seed(0, "compare", 3) != child_seed(0, "compare", 4)
    True
    """
    words = [int(seed)] + [zlib.crc32(k.encode()) if isinstance(k, str) else int(k) for k in keys]
    return int(np.random.SeedSequence(words).generate_state(1)[0])


@lru_cache(maxsize=8)
def _model(resolution: str):
    from ..datasets.resolutions import load_resolution

    return load_resolution(resolution)


def face_pairs(resolution: str, n: int, seed: int):
    """The face model at a resolution and ``n`` seeded pairs on it.

    Parameters
    ----------
    resolution : {"sparse", "mediate", "dense", "full"}
    n : int
    seed : int
        Pair ``i`` is ``sample_pair(model, seed + i)``.

    Returns
    -------
    model : FaceModel
    pairs : list of FacePair
    """
    from ..datasets import sample_pairs

    model = _model(resolution)
    return model, sample_pairs(model, n, seed=seed)


# ----------------------------------------------------------------------------- methods


def sslpa_defaults() -> dict:
    """FaceDriver's library defaults that define an SSLPA configuration.

    Read from the signature, so the report names whatever the library currently uses.

    Returns
    -------
    dict
        ``method, dim, beta, patches, k, reg, formulation``.
    """
    from ..solve import FaceDriver

    params = inspect.signature(FaceDriver.__init__).parameters
    return {name: params[name].default for name in ("method", "dim", "beta", "patches", "k", "reg", "formulation")}


def sslpa_configuration(method: str | None = None, **overrides) -> str:
    """One line naming an SSLPA configuration, defaults filled in.

    Examples
    --------
    >>> sslpa_configuration("lle")  # doctest: +SKIP
    'LLE patches (reg 0.001), face-ring patches, beta 10, displacement formulation'
    """
    cfg = dict(sslpa_defaults(), **overrides)
    if method is not None:
        cfg["method"] = method
    model = f"LTSA patches, d = {cfg['dim']}" if cfg["method"] == "ltsa" else f"LLE patches (reg {cfg['reg']:g})"
    patch = cfg["patches"] if cfg["patches"] != "k-ring" else f"{cfg['k']}-ring"
    return f"{model}, {patch} patches, beta {cfg['beta']:g}, {cfg['formulation']} formulation"


@dataclass(frozen=True)
class MethodSpec:
    """A driver by name with parameters, under a label for tables and plots.

    Attributes
    ----------
    label : str
    driver : str
        A :func:`facedrive.drivers.driver_names` entry.
    params : tuple of (name, value)
        Constructor parameters beyond the defaults.
    """

    label: str
    driver: str
    params: tuple = ()

    @property
    def is_sslpa(self) -> bool:
        return self.driver.startswith("sslpa-")

    def build(self, mesh, markers, *, fast: bool = True):
        """Set the driver up. ``fast`` skips SSLPA's N x m operator (same answer, cheaper set-up)."""
        from ..drivers import make_driver

        params = dict(self.params)
        if fast and self.is_sslpa:
            params.setdefault("operator", False)
        return make_driver(self.driver, mesh, markers, **params)


def sslpa_methods(**params) -> list[MethodSpec]:
    """SSLPA with LLE and with LTSA patches, library defaults except ``params``."""
    extra = tuple(sorted(params.items()))
    return [MethodSpec("sslpa-lle", "sslpa-lle", extra), MethodSpec("sslpa-ltsa", "sslpa-ltsa", extra)]


def drive_rms(spec: MethodSpec, mesh, markers, target, *, errors: bool = False):
    """Drive ``mesh`` to ``target`` at ``markers`` and measure the RMS against ``target``.

    Parameters
    ----------
    spec : MethodSpec
    mesh : Mesh
        The neutral source.
    markers : (m,) int array
    target : (N, 3) array
        The true target face; the motion data are its rows at ``markers``.
    errors : bool
        Also return the per-vertex error.

    Returns
    -------
    rms : float
        ``sqrt(||X - X*||_F^2 / N)`` in cm.
    result : (N, 3) array
    per_vertex : (N,) array, only with ``errors=True``
    """
    from ..solve import rms

    driver = spec.build(mesh, markers)
    result = driver.drive(target[markers])
    value = rms(result, target)
    if errors:
        return value, result, np.linalg.norm(result - target, axis=1)
    return value, result


# ----------------------------------------------------------------------------- files


def write_csv(path: Path, rows: list[dict], columns: list[str] | None = None) -> Path:
    """Write rows as CSV (atomically); floats with 8 significant digits.

    Parameters
    ----------
    path : Path
    rows : list of dict
    columns : list of str, optional
        Column order; default the keys of the first row (then any new keys).

    Returns
    -------
    Path
    """
    if columns is None:
        columns = []
        for row in rows:
            columns += [k for k in row if k not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in row.items()})
    text = buffer.getvalue()
    atomic_write(path, lambda tmp: tmp.write_text(text))
    return path




def save_figure(figure, path: Path) -> Path:
    """Save a figure as PNG, atomically."""
    atomic_write(path, lambda tmp: figure.savefig(tmp, format="png", facecolor="white", bbox_inches="tight"))
    return path


def markdown_table(rows: list[dict], columns: list[tuple[str, str]], formats: dict | None = None) -> str:
    """A Markdown table.

    Parameters
    ----------
    rows : list of dict
    columns : list of (key, header)
    formats : dict key -> format spec (e.g. ``".4f"``), optional

    Examples
    --------
    >>> print(markdown_table([{"a": 1.23456}], [("a", "A")], {"a": ".2f"}))
    | A |
    |---|
    | 1.23 |
    """
    formats = formats or {}
    lines = ["| " + " | ".join(h for _, h in columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    for row in rows:
        cells = []
        for key, _ in columns:
            value = row.get(key, "")
            if isinstance(value, float) and not np.isfinite(value):
                cells.append("-")
            elif key in formats and isinstance(value, (int, float, np.floating, np.integer)):
                cells.append(format(value, formats[key]))
            else:
                cells.append(str(value))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summarise(rows: list[dict], keys: list[str], value: str = "rms") -> list[dict]:
    """Mean, standard deviation and count of ``value`` per group of ``keys``, in first-seen order.

    Examples
    --------
    >>> summarise([{"m": "a", "rms": 1.0}, {"m": "a", "rms": 3.0}], ["m"])
    [{'m': 'a', 'mean': 2.0, 'std': 1.0, 'n': 2}]
    """
    groups: dict[tuple, list] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in keys), []).append(row[value])
    return [dict(zip(keys, key), mean=float(np.mean(v)), std=float(np.std(v)), n=len(v)) for key, v in groups.items()]


_COLOUR_ORDER = ("sslpa-ltsa", "sslpa-lle", "laplacian", "rbf", "rbf-tps", "biharmonic", "arap")


def method_colour(label: str):
    """One colour per method in every plot (its variants share the base method's colour)."""
    import matplotlib

    base = label.split(" (")[0]
    palette = matplotlib.colormaps["tab10"].colors
    index = _COLOUR_ORDER.index(base) if base in _COLOUR_ORDER else len(_COLOUR_ORDER) + zlib.crc32(base.encode()) % 3
    return palette[index % len(palette)]


@contextmanager
def progress_bar(enabled: bool = True):
    """A rich progress display on stderr; yields ``(add_task, advance)``.

    ``add_task(description, total) -> task`` and ``advance(task, amount=1)``; both do
    nothing when ``enabled`` is False.
    """
    if not enabled:
        yield (lambda description, total: None), (lambda task, amount=1: None)
        return
    from ..progress import stderr_progress

    with stderr_progress(transient=False) as progress:
        yield ((lambda description, total: progress.add_task(description, total=total)),
               (lambda task, amount=1: progress.advance(task, amount)))
