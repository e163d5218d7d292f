"""Seeded data of the experiments.

Seeds. Pair ``i`` of a run is ``sample_pair(model, seed + i)`` at every resolution: the
resolutions share the model's identity and expression coefficients, so pair ``i`` is the
same person with the same expression on the sparse, mediate, dense and full face. Random
feature vertices are drawn with :func:`child_seed` of the run's seed and of keys naming
the experiment, the pair and the draw, so no two draws share a stream and a rerun gives
the same numbers.

Units. The ICT-FaceKit head is in centimetres; every RMS here is in cm.
"""

from __future__ import annotations

import zlib
from functools import lru_cache

import numpy as np

__all__ = ["child_seed", "face_pairs"]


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
