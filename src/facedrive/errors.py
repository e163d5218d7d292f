"""The one exception type facedrive raises for bad input, and the checks that raise it.

Every check at the public boundary raises :class:`FaceDriveError` with a one-line message
that names the offending file or argument and what was expected; the CLI turns it into
exit code 2 without a traceback.

The small validation vocabulary below (scikit-learn's parameter-constraints idea without
its framework) is the one way facedrive checks a scalar or a choice: ``one_of``,
``positive_int``, ``non_negative_int``, ``positive_number`` and ``vertex_indices``; and,
for a dataclass of options, ``constrained`` (a field's check declared next to its default)
with ``check_fields``. One integer rule holds everywhere: Python or numpy integers only,
never booleans and never floats, not even ``2.0``. Every
function takes the value and the name to put in the message (``"--beta"`` on the command
line, ``"beta"`` in the API), so a message always names the thing the user typed.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = [
    "FaceDriveError",
    "one_of",
    "positive_int",
    "non_negative_int",
    "positive_number",
    "vertex_indices",
    "real_array",
    "constrained",
    "check_fields",
    "choice",
    "integer",
    "boolean",
    "quoted",
    "quoted_list",
]


class FaceDriveError(ValueError):
    """Bad input: a file, argument or array that facedrive cannot use.

    Subclasses ``ValueError`` so that callers who already catch ``ValueError`` keep working.
    """


def quoted(value, limit: int = 60) -> str:
    """A user's string as a one-line message shows it: quoted, control characters escaped, cut to ``limit``.

    Examples
    --------
    >>> print(quoted("jaw" + chr(10) + "left"), quoted("x" * 100, limit=5))
    'jaw\\nleft' 'xxxxx...'
    """
    text = repr(str(value))[1:-1]
    return f"'{text[:limit]}...'" if len(text) > limit else f"'{text}'"


def quoted_list(names, limit: int = 5) -> str:
    """The first ``limit`` of ``names``, each :func:`quoted`, and how many more there are.

    Examples
    --------
    >>> print(quoted_list(["jaw", "chin"]), "/", quoted_list("abcdefg", limit=2))
    'jaw', 'chin' / 'a', 'b' and 5 more
    """
    shown = ", ".join(quoted(n) for n in list(names)[:limit])
    more = len(names) - limit
    return shown + (f" and {more} more" if more > 0 else "")


def one_of(value, choices, name: str):
    """``value`` if it is one of ``choices``, else a :class:`FaceDriveError` listing them.

    Parameters
    ----------
    value : object
    choices : iterable of str (or other hashables)
    name : str
        What to call the argument in the message.

    Examples
    --------
    >>> one_of("ltsa", ("ltsa", "lle"), "method")
    'ltsa'
    >>> one_of("pca", ("ltsa", "lle"), "method")
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: method must be one of ltsa, lle, got 'pca'
    """
    choices = tuple(choices)
    try:
        ok = value in choices
    except TypeError:  # unhashable or uncomparable
        ok = False
    if not ok:
        raise FaceDriveError(f"{name} must be one of {', '.join(map(str, choices))}, got {value!r}")
    return value


def _integer(value, name: str, what: str) -> int:
    # One rule for every integer argument: Python or numpy integers, never booleans and
    # never floats (2.0 is refused like 2.5, so a typo cannot silently truncate).
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise FaceDriveError(f"{name} must be {what}, got {value!r}")
    return int(value)


def positive_int(value, name: str, *, minimum: int = 1) -> int:
    """``value`` as an int, or a :class:`FaceDriveError` unless it is an integer >= ``minimum``.

    Booleans and floats (even ``2.0``) are refused: one rule for every integer argument.

    Examples
    --------
    >>> positive_int(3, "k")
    3
    >>> positive_int(True, "k")
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: k must be an integer >= 1, got True
    """
    what = f"an integer >= {minimum}"
    number = _integer(value, name, what)
    if number < minimum:
        raise FaceDriveError(f"{name} must be {what}, got {value!r}")
    return number


def non_negative_int(value, name: str) -> int:
    """``value`` as an int, or a :class:`FaceDriveError` unless it is an integer >= 0.

    Examples
    --------
    >>> non_negative_int(0, "seed")
    0
    """
    return positive_int(value, name, minimum=0)


def positive_number(value, name: str, *, allow_inf: bool = False) -> float:
    """``value`` as a float, or a :class:`FaceDriveError` naming ``name`` unless it is > 0.

    Parameters
    ----------
    value : number or numeric string
    name : str
    allow_inf : bool
        Accept ``inf`` (for example ``beta=inf``, hard constraints). NaN is always refused.

    Examples
    --------
    >>> positive_number("30", "frame rate")
    30.0
    >>> positive_number(float("inf"), "beta", allow_inf=True)
    inf
    """
    if isinstance(value, (bool, np.bool_, complex)):
        raise FaceDriveError(f"{name} must be a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise FaceDriveError(f"{name} must be a number, got {value!r}") from None
    if math.isnan(number) or number <= 0 or (math.isinf(number) and not allow_inf):
        raise FaceDriveError(f"{name} must be positive{'' if allow_inf else ' and finite'}, got {value!r}")
    return number


def vertex_indices(indices, n_vertices: int, name: str, *, allow_empty: bool = False, unique: bool = True) -> np.ndarray:
    """Check vertex indices: a 1-D array of integers in ``0..n_vertices-1``, distinct.

    Floats are refused, integral or not (``[2.0]`` like ``[2.5]``): the one integer rule of
    :func:`positive_int` and of the index-file readers.

    Parameters
    ----------
    indices : (m,) array-like of int
    n_vertices : int
    name : str
    allow_empty : bool
        Accept an empty list (for example no anchors).
    unique : bool
        Refuse an index listed twice.

    Returns
    -------
    (m,) int64 array

    Examples
    --------
    >>> vertex_indices([0, 2], 3, "markers")
    array([0, 2])
    >>> vertex_indices([0, 3], 3, "markers")
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: markers: index 3 (entry 1) is outside the mesh's 0..2
    """
    if isinstance(indices, (str, bytes)):
        raise FaceDriveError(f"{name}: expected a 1-D array of vertex indices, got a string")
    try:
        arr = np.asarray(indices)
    except (TypeError, ValueError):
        raise FaceDriveError(f"{name}: expected a 1-D array of vertex indices") from None
    if arr.ndim != 1 or (arr.size == 0 and not allow_empty):
        raise FaceDriveError(f"{name}: expected a non-empty 1-D array of vertex indices, got shape {arr.shape}")
    if arr.size == 0:
        return arr.astype(np.int64)
    # the one integer rule (as positive_int and the index-file readers): integers only, so [2.0] is refused like
    # [2.5] and a float that arrived by mistake cannot silently become an index
    if not np.issubdtype(arr.dtype, np.integer) or arr.dtype == bool:
        raise FaceDriveError(f"{name}: vertex indices must be integers, got dtype {arr.dtype}")
    arr = arr.astype(np.int64)
    bad = (arr < 0) | (arr >= n_vertices)
    if bad.any():
        raise FaceDriveError(
            f"{name}: index {int(arr[bad][0])} (entry {int(np.flatnonzero(bad)[0])}) is outside the mesh's "
            f"0..{n_vertices - 1}"
        )
    if unique:
        uniq, counts = np.unique(arr, return_counts=True)
        if (counts > 1).any():
            raise FaceDriveError(f"{name}: vertex {int(uniq[counts > 1][0])} is listed more than once")
    return arr


def real_array(value, name: str) -> np.ndarray:
    """``value`` as a float64 array, or a :class:`FaceDriveError` unless it holds real numbers.

    Strings, arrays of strings or objects, booleans, complex numbers (which a plain
    ``np.asarray(..., float)`` would silently cast or refuse with a raw error) and ragged
    nested lists are all refused with a message naming ``name``.

    Examples
    --------
    >>> real_array([[1, 2, 3]], "positions")
    array([[1., 2., 3.]])
    >>> real_array([1j], "positions")
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: positions must be real numeric values, got dtype complex128
    """
    if isinstance(value, (str, bytes)):
        raise FaceDriveError(f"{name} must be an array of numbers, got a string")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise FaceDriveError(f"{name} must be a rectangular array of numbers (ragged or mixed input)") from None
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise FaceDriveError(f"{name} must be real numeric values, got dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


# ----------------------------------------------------------------------------- declared constraints


def constrained(default=None, *, check, help: str = "", default_factory=None):
    """A dataclass field whose constraint is declared once, next to its default.

    ``check(value, name)`` returns the value to store (converted) or raises
    :class:`FaceDriveError`; :func:`check_fields` runs every field's check, so the API's
    errors and the command line's help come from the same declaration.

    Examples
    --------
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Options:
    ...     units: str = constrained("cm", check=choice(("mm", "cm", "m")), help="mesh units")
    ...     def __post_init__(self):
    ...         check_fields(self)
    >>> Options().units
    'cm'
    >>> Options(units="inch")
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: units must be one of mm, cm, m, got 'inch'
    """
    import dataclasses

    metadata = {"check": check, "help": help}
    if default_factory is not None:
        return dataclasses.field(default_factory=default_factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def check_fields(obj) -> None:
    """Run the declared check of every :func:`constrained` field of a (frozen) dataclass instance."""
    import dataclasses

    for f in dataclasses.fields(obj):
        check = f.metadata.get("check")
        if check is not None:
            object.__setattr__(obj, f.name, check(getattr(obj, f.name), f.name))


def choice(options, *, allow_none: bool = False):
    """A check for :func:`constrained`: one of ``options`` (or None)."""
    options = tuple(options)

    def check(value, name):
        if value is None and allow_none:
            return None
        return one_of(value, options, name)

    check.options = options
    return check


def integer(minimum: int = 1):
    """A check for :func:`constrained`: an integer >= ``minimum`` (the one integer rule)."""
    return lambda value, name: positive_int(value, name, minimum=minimum)


def boolean(value, name: str) -> bool:
    """A check for :func:`constrained`: a real ``bool`` (``0`` / ``"yes"`` are refused).

    Examples
    --------
    >>> boolean(True, "stabilise")
    True
    """
    if not isinstance(value, (bool, np.bool_)):
        raise FaceDriveError(f"{name} must be True or False, got {value!r}")
    return bool(value)
