"""An offline page to check and move a head's landmarks by hand: ``facedrive landmarks MESH --pick``.

One HTML file made like ``facedrive view``'s review page (:func:`facedrive.export.review.three_page`:
three.js embedded as ``data:`` URLs, the data as escaped JSON). It shows the mesh turned
into the head's own frame (when the landmarks were found), each landmark as a dot (green
at or above the confidence threshold, red below it) and a list of them with their
confidences; the user selects a landmark, clicks the mesh (the nearest corner of the
clicked triangle becomes it) and saves ``landmarks.json`` (landmark name -> vertex, the
format ``facedrive landmarks -o`` writes and ``facedrive register --landmarks`` reads).

For scripted checks the page exposes ``window.facedrivePicker``: ``ready``, ``names``,
``select(name)``, ``pickVertex(index)``, ``pickAt(x, y)`` (normalised device
coordinates), ``screenOf(index)``, ``landmarks()``, ``selected()`` and ``save()``
(returns the saved text); ``<pre id="report">`` holds the same state as JSON.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError
from ..files import atomic_write
from ..mesh import as_mesh, triangulate
from .review import three_page

__all__ = ["PickerPage", "write_picker_page"]


@dataclass(frozen=True)
class PickerPage:
    """What :func:`write_picker_page` wrote.

    Attributes
    ----------
    path : Path
    n_vertices : int
    placed : int
        Landmarks shown placed (the rest are for the user to place).
    file_bytes : int
    """

    path: Path
    n_vertices: int
    placed: int
    file_bytes: int


def write_picker_page(path, mesh, names, *, vertices=None, confidence=None, frame=None,
                      low_confidence: float = 0.5, title: str | None = None, message: str = "") -> PickerPage:
    """Write the landmark picker page for ``mesh``.

    Parameters
    ----------
    path : str or Path
        Output page ending in ``.html``; written atomically.
    mesh : Mesh
    names : sequence of str
        The landmarks, in the order the saved file lists them.
    vertices : dict of str -> int, optional
        Where each landmark is now (missing names are shown unplaced).
    confidence : dict of str -> float, optional
        0..1 per landmark, shown beside it.
    frame : (3, 3) float, optional
        Rows: the subject's left, up and forward in the mesh's coordinates; the page
        shows the mesh turned into it (facing the viewer). Without it, as it is.
    low_confidence : float
        Landmarks under it are drawn red.
    title : str, optional
        Default the mesh's source name.
    message : str
        A line shown on the page (what detection said).

    Returns
    -------
    PickerPage

    Raises
    ------
    FaceDriveError
        On a wrong suffix or a landmark vertex that is not one of the mesh's.

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> page = write_picker_page("/tmp/picker.html", load_face_model().mesh(), ["nose_tip"],
    ...                          vertices={"nose_tip": 4857}, confidence={"nose_tip": 0.9})
    >>> page.placed
    1
    """
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise FaceDriveError(f"-o {path}: a picker page must end in .html")
    mesh = as_mesh(mesh, name="mesh")
    names = [str(n) for n in names]
    vertices, confidence = dict(vertices or {}), dict(confidence or {})
    placed = {}
    for name in names:
        v = vertices.get(name)
        if v is None:
            placed[name] = None
            continue
        if not 0 <= int(v) < mesh.n_vertices:
            raise FaceDriveError(f"landmarks: {name} is vertex {v}, the mesh has {mesh.n_vertices} vertices")
        placed[name] = int(v)
    shown = mesh.vertices - mesh.vertices.mean(axis=0)
    if frame is not None:
        shown = shown @ np.asarray(frame, dtype=np.float64).T
    shown = shown / max(float(np.abs(shown).max()), 1e-300)  # the scene is about one unit across
    payload = {"title": title if title is not None else str(mesh.source), "message": message,
               "names": names, "landmarks": placed,
               "confidence": {n: (None if confidence.get(n) is None else round(float(confidence[n]), 4))
                              for n in names},
               "lowConfidence": float(low_confidence),
               "vertices": np.round(shown, 6).tolist(), "triangles": triangulate(mesh.faces).tolist()}
    page = three_page("picker.html", payload, payload["title"], ["three", "three/core", "three/addons/OrbitControls"])
    atomic_write(path, lambda tmp: tmp.write_text(page, encoding="utf-8"))
    return PickerPage(path, mesh.n_vertices, sum(v is not None for v in placed.values()), path.stat().st_size)
