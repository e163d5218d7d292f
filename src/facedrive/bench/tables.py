"""Tables of an experiment: CSV files, Markdown tables and group summaries."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ..files import atomic_write

__all__ = ["write_csv", "markdown_table", "summarise"]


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
    return [dict(zip(keys, key, strict=False), mean=float(np.mean(v)), std=float(np.std(v)), n=len(v))
            for key, v in groups.items()]
