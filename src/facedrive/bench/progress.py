"""Progress of an experiment on stderr, and the one sweep generator that counts it."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

__all__ = ["progress_bar", "Case", "sweep"]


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


@dataclass(frozen=True)
class Case:
    """One job of a sweep: a face pair of a resolution and one of the experiment's jobs on it.

    Attributes
    ----------
    resolution : str
    model : FaceModel
    index : int
        The pair's index (its seed is the run's seed plus it).
    pair : FacePair
    mesh : Mesh
        The pair's source face.
    prepared : object
        What ``prepare`` returned for this pair (for example its feature vertices).
    job : object
        One item of the resolution's jobs (for example a method, or a method and a beta).
    job_index : int
        Its position in the jobs (0 for the first job of each pair).
    """

    resolution: str
    model: object
    index: int
    pair: object
    mesh: object
    prepared: object
    job: object
    job_index: int


def sweep(config, description: str, pairs: dict, jobs, prepare=None):
    """Every job on every pair of every resolution, in that order, counted on one progress bar.

    The one loop of the experiments (resolution -> pair -> job): the bar's total is known
    before the first job and it advances after each.

    Parameters
    ----------
    config : BenchConfig
        Its ``seed`` seeds the pairs, its ``progress`` switches the bar.
    description : str
        The bar's label.
    pairs : dict resolution -> int
        How many pairs on each resolution.
    jobs : sequence, or callable (resolution, model) -> sequence
        The jobs on each pair.
    prepare : callable (resolution, model, index, pair) -> object, optional
        Per-pair data computed once, before the pair's jobs (``Case.prepared``).

    Yields
    ------
    Case

    Examples
    --------
    >>> from facedrive.bench import BenchConfig
    >>> config = BenchConfig(out="bench-out", progress=False)
    >>> [(c.resolution, c.index, c.job) for c in sweep(config, "demo", {"sparse": 2}, ["a", "b"])]
    [('sparse', 0, 'a'), ('sparse', 0, 'b'), ('sparse', 1, 'a'), ('sparse', 1, 'b')]
    """
    from .data import face_pairs

    plan = []
    for resolution, n in pairs.items():
        model, faces = face_pairs(resolution, n, config.seed)
        plan.append((resolution, model, faces, list(jobs(resolution, model) if callable(jobs) else jobs)))
    with progress_bar(config.progress) as (add_task, advance):
        task = add_task(description, sum(len(faces) * len(work) for _, _, faces, work in plan))
        for resolution, model, faces, work in plan:
            for index, pair in enumerate(faces):
                prepared = prepare(resolution, model, index, pair) if prepare is not None else None
                mesh = model.mesh(pair.source)
                for job_index, job in enumerate(work):
                    yield Case(resolution, model, index, pair, mesh, prepared, job, job_index)
                    advance(task)
