"""The paper's experiments (section 4) on the real ICT head, against the baselines.

One module an experiment, each a function ``run(config) -> ExperimentResult`` that writes
CSV tables, PNG plots and a Markdown section into ``config.out``:

``beta`` (:mod:`.beta`)
    fig. 7: RMS against the weight beta of the motion data, LLE and LTSA patches.
``selection`` (:mod:`.selection`)
    fig. 9-11: manual against random feature vertices, per resolution.
``extra-labels`` (:mod:`.extra_labels`)
    fig. 14-15: RMS against the number of random extras added to the manual set.
``compare`` (:mod:`.compare`)
    fig. 20-22: every driver on 320 feature vertices, on the dense face and the full
    11,248-vertex surface; set-up and per-frame times; rendered comparisons.

:mod:`.verdicts` decides each of the paper's claims from the measured numbers and
:mod:`.report` assembles ``results.md``. The command is ``facedrive bench NAME``
(:mod:`.cli`).

Examples
--------
>>> from facedrive.bench import BenchConfig, run_experiments
>>> results = run_experiments(["beta"], BenchConfig(out="bench-out", quick=True))  # doctest: +SKIP
"""

from __future__ import annotations

from .config import EXPERIMENTS, BenchConfig, ExperimentResult
from .runner import run_experiments

__all__ = ["EXPERIMENTS", "BenchConfig", "ExperimentResult", "run_experiments"]
