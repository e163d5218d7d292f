"""``results.md``: the experiments' figures and tables, the paper's numbers beside ours, verdicts.

Everything in the report is generated from an :class:`~facedrive.bench.config.ExperimentResult`
list: the sizes the run used, the SSLPA configuration read from the library's defaults, the
tables, and each claim's status from :mod:`facedrive.bench.verdicts`.
"""

from __future__ import annotations

import platform
import re
import shutil
from pathlib import Path

import numpy as np

from ..files import atomic_write
from .config import BenchConfig, ExperimentResult
from .methods import sslpa_configuration
from .paper import PAPER_MEAN_RMS, PAPER_TO_OURS
from .tables import markdown_table

__all__ = ["experiment_markdown", "results_markdown", "write_results", "verdict_lines"]

_STATUS_MARK = {"holds": "holds", "partly holds": "partly holds", "does not hold": "**does not hold**",
                "not tested": "not tested"}


def verdict_lines(verdicts) -> str:
    """A Markdown list: claim, status, the numbers that decided it.

    Parameters
    ----------
    verdicts : sequence of Verdict

    Returns
    -------
    str

    Examples
    --------
    >>> from facedrive.bench.verdicts import Verdict
    >>> verdict_lines([Verdict("a claim", "holds", "1 < 2.")])
    '- *a claim*: **holds**. 1 < 2.'
    """
    return "\n".join(f"- *{v.claim}*: **{v.status}**. {v.evidence}" for v in verdicts)


def experiment_markdown(result: ExperimentResult, config: BenchConfig, level: int = 1) -> str:
    """One experiment's section: its body, its verdicts and its running time.

    Parameters
    ----------
    result : ExperimentResult
    config : BenchConfig
        For the size level and seed quoted at the end.
    level : int
        Heading level of the section's title (1 in ``<name>.md``, 2 inside ``results.md``).

    Returns
    -------
    str
    """
    head = "#" * level
    parts = [f"{head} {result.title}", "", result.markdown.strip(), ""]
    if result.verdicts:
        parts += [f"{head}# The paper's claims, checked", "", verdict_lines(result.verdicts), ""]
    parts += [f"*Size level `{config.size}`, seed {config.seed}; this experiment took {result.seconds:.0f} s.*", ""]
    return "\n".join(parts)


def _machine() -> str:
    import os

    return (f"{platform.machine()} {platform.system()}, {os.cpu_count()} logical CPUs, Python "
            f"{platform.python_version()}, numpy {np.__version__}")


def _paper_table(results: list[ExperimentResult]) -> str:
    compare = next((r for r in results if r.name == "compare"), None)
    if compare is None or "means" not in compare.summary:
        return ""
    lines = []
    for where, means in compare.summary["means"].items():
        ours = {paper: means.get(label) for paper, label in PAPER_TO_OURS.items()}
        if any(v is None for v in ours.values()):
            continue
        lts_paper, lts_ours = PAPER_MEAN_RMS["LTS patch"], ours["LTS patch"]
        rows = []
        for paper, label in PAPER_TO_OURS.items():
            rows.append({"method": f"{paper} (`{label}`)", "paper": PAPER_MEAN_RMS[paper],
                         "paper_ratio": PAPER_MEAN_RMS[paper] / lts_paper, "ours": ours[paper],
                         "ours_ratio": ours[paper] / lts_ours,
                         "paper_rank": sorted(PAPER_MEAN_RMS, key=PAPER_MEAN_RMS.get).index(paper) + 1,
                         "ours_rank": sorted(ours, key=ours.get).index(paper) + 1})
        n = compare.summary["pairs"][where]
        lines += [f"**{where}** ({n} pair{'s' if n != 1 else ''}, "
                  f"{compare.summary['n_features'][where]} feature vertices):", "",
                  markdown_table(rows, [("method", "method"), ("paper", "paper mean RMS (its units)"),
                                        ("paper_ratio", "paper / LTS"), ("paper_rank", "paper rank"),
                                        ("ours", "our mean RMS (cm)"), ("ours_ratio", "ours / LTS"),
                                        ("ours_rank", "our rank")],
                                 {"paper": ".4f", "paper_ratio": ".3f", "ours": ".5f", "ours_ratio": ".3f"}), ""]
    return "\n".join(lines)


def _sizes_table(results: list[ExperimentResult]) -> str:
    rows = []
    for r in results:
        text = ", ".join(f"{k} {_fmt(v)}" for k, v in r.sizes.items())
        rows.append({"experiment": f"`{r.name}`", "sizes": text, "time": f"{r.seconds:.0f} s"})
    return markdown_table(rows, [("experiment", "experiment"), ("sizes", "sizes"), ("time", "wall time")])


def _fmt(value) -> str:
    if isinstance(value, dict):
        return "{" + "; ".join(f"{k}: {_fmt(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "(" + ", ".join(_fmt(v) for v in value) + ")"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def results_markdown(results: list[ExperimentResult], config: BenchConfig, command: str = "") -> str:
    """The whole report.

    Parameters
    ----------
    results : list of ExperimentResult
    config : BenchConfig
    command : str
        The command line that produced it, quoted in the report.

    Returns
    -------
    str
        Markdown; images linked by bare file name (the output folder's layout).
    """
    verdicts = [v for r in results for v in r.verdicts]
    contradicted = [v for v in verdicts if v.status in ("does not hold", "partly holds")]
    lines = [
        "# Reproducing the paper's experiments on a real head",
        "",
        "Zhang et al., *Data-driven facial animation via semi-supervised local patch alignment*, "
        "Pattern Recognition 57 (2016), section 4, reproduced on the ICT-FaceKit head (real scans, centimetres) "
        "instead of the paper's FaceGen and hand-made heads. Every number, verdict and sentence below that states "
        "a result was generated from the measurements by `facedrive bench`"
        + (f" (`{command}`)" if command else "") + ".",
        "",
        "## Set-up",
        "",
        "- **Data**: the ICT-FaceKit skin (11,248 vertices, quads) and three resolutions decimated from it to the "
        "paper's vertex counts (sparse 620, mediate 3,220, dense 6,174; every decimated vertex is a vertex of the "
        "full mesh, `facedrive.datasets.resolutions`). A pair is a random person (20 identity modes, N(0, 1) "
        "weights) without and with a random mix of 1-4 expression blendshapes (weights 0.3-1); pair `i` has seed "
        f"`{config.seed} + i` and is the same face at every resolution.",
        "- **Feature vertices**: the manual sets of 30 / 60 / 120 points (Multi-PIE landmarks, contour midpoints "
        "and cheek / chin / forehead fill, `facedrive.datasets.features`), random vertices drawn from the whole "
        "head, and manual plus random extras, with seeds derived from the run's seed.",
        f"- **SSLPA**: the library defaults of `FaceDriver`: {sslpa_configuration('ltsa')} for `sslpa-ltsa`; "
        f"{sslpa_configuration('lle')} for `sslpa-lle`. Only the experiment's own variable changes "
        "(beta in `beta`; the formulation in the `(absolute)` rows of `compare`).",
        "- **Units**: RMS = sqrt(||X - X*||_F^2 / N) over all vertices, in cm. The paper's heads have other "
        "units and scales, so compare ratios and rankings with the paper, not absolute values.",
        f"- **Machine**: {_machine()}.",
        "",
        "Sizes of this run:",
        "",
        _sizes_table(results),
        "",
        "## The paper's claims, checked",
        "",
        "Each status is computed from the measured means (tolerances in `facedrive/bench/verdicts.py`); the "
        "numbers behind each one are listed in its experiment's section below.",
        "",
        markdown_table([{"claim": v.claim, "status": _STATUS_MARK[v.status], "experiment": f"`{v.experiment}`"}
                        for v in verdicts], [("claim", "the paper's claim"), ("status", "on our data"),
                                             ("experiment", "experiment")]),
        "",
    ]
    tested = [v for v in verdicts if v.status != "not tested"]
    if contradicted:
        failed = sum(v.status == "does not hold" for v in contradicted)
        lines += [f"**Our numbers contradict the paper in {len(contradicted)} of the {len(tested)} checks** "
                  f"({failed} do not hold, {len(contradicted) - failed} hold only in part). "
                  "In each case, the paper's claim and what we measured:", ""]
        lines += [f"- The paper: *{v.claim}*. Here it **{v.status}**: {v.evidence}" for v in contradicted]
        lines.append("")
    else:
        lines += [f"None of the {len(tested)} checked claims is contradicted by this run.", ""]
    paper = _paper_table(results)
    if paper:
        lines += ["## The paper's numbers beside ours (fig. 20)", "",
                  "The paper's mean RMS is in its own units on a FaceGen head; ours is in cm on the ICT head. Only "
                  "the ratios to the LTS patch and the ranks are comparable.", "", paper]
    compare = next((r for r in results if r.name == "compare"), None)
    if compare is not None and compare.summary.get("best_text"):
        lines += ["## Which SSLPA configuration is best", "", compare.summary["best_text"], ""]
    for r in results:
        lines += [experiment_markdown(r, config, level=2)]
    return "\n".join(lines).rstrip() + "\n"


def write_results(results: list[ExperimentResult], config: BenchConfig, command: str = "",
                  docs_dir: Path | None = None) -> list[Path]:
    """Write ``<out>/results.md`` and, with ``docs_dir``, ``docs_dir/results.md`` too.

    In the docs copy the images are copied to ``docs_dir/img/results/`` and relinked.

    Parameters
    ----------
    results : list of ExperimentResult
    config : BenchConfig
        ``config.out`` holds the experiments' files.
    command : str
        The command line, quoted in the report.
    docs_dir : Path, optional
        E.g. ``Path("docs")``.

    Returns
    -------
    list of Path
        The files written.
    """
    text = results_markdown(results, config, command)
    written = [config.out / "results.md"]
    atomic_write(written[0], lambda tmp: tmp.write_text(text))
    if docs_dir is not None:
        docs_dir = Path(docs_dir)
        images = docs_dir / "img" / "results"
        images.mkdir(parents=True, exist_ok=True)
        current = {name for r in results for name in r.figures}
        for stale in images.glob("*.png"):  # pictures of an earlier, differently sized run
            if stale.name not in current:
                stale.unlink()
        docs_text = text
        for r in results:
            for name in r.figures:
                target = images / name
                atomic_write(target, lambda tmp, src=config.out / name: shutil.copyfile(src, tmp))
                docs_text = re.sub(rf"\]\({re.escape(name)}\)", f"](img/results/{name})", docs_text)
        written.append(docs_dir / "results.md")
        atomic_write(written[-1], lambda tmp: tmp.write_text(docs_text))
    return written
