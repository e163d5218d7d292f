"""Figures of an experiment: headless matplotlib figures, saved atomically, one colour per method."""

from __future__ import annotations

import zlib
from pathlib import Path

from ..export.render import new_figure  # the one figure factory, shared with the renders
from ..files import atomic_write

__all__ = ["new_figure", "save_figure", "method_colour"]


def save_figure(figure, path: Path) -> Path:
    """Save a figure as PNG, atomically."""
    atomic_write(path, lambda tmp: figure.savefig(tmp, format="png", facecolor="white", bbox_inches="tight"))
    return path


_COLOUR_ORDER = ("sslpa-ltsa", "sslpa-lle", "laplacian", "rbf", "rbf-tps", "biharmonic", "arap")


def method_colour(label: str):
    """One colour per method in every plot (its variants share the base method's colour)."""
    import matplotlib

    base = label.split(" (")[0]
    palette = matplotlib.colormaps["tab10"].colors
    index = _COLOUR_ORDER.index(base) if base in _COLOUR_ORDER else len(_COLOUR_ORDER) + zlib.crc32(base.encode()) % 3
    return palette[index % len(palette)]
