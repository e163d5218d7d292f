"""A self-contained review page for a driven take: ``facedrive view OUT.glb``.

One HTML file, no network needed: three.js r187 (MIT, vendored in ``facedrive/export/three``
with its licence) is embedded through an import map of ``data:`` URLs, and the GLB itself as
base64. The page plays the morph-target animation with a timeline scrubber, and with the take
and its marker map also shows, per frame, the markers (the take's markers stabilised and
retargeted onto the mesh, as ``facedrive animate`` does with its defaults) and the driven
surface points (the mapped vertices of the animated mesh), and plots the per-frame residual
between them (RMS distance in mesh units) with a cursor at the current time.

For scripted checks the page exposes ``window.facedrive`` (``ready``, ``setTime(s)``,
``play()``, ``pause()``, ``time()``, ``duration``) and reads ``#t=SECONDS`` (show that time,
paused) or ``#play`` from its URL.
"""

from __future__ import annotations

import base64
import html
import json
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError
from ..files import atomic_write
from ..mesh import as_mesh
from .gltf import read_glb

__all__ = ["ReviewPage", "write_review_page", "script_json", "build_page", "three_page", "THREE_VERSION"]

THREE_VERSION = "r187"
# bare names for the vendored modules; their relative imports are rewritten to these
_MODULES = {
    "three": ("three.module.js", {"./three.core.js": "three/core"}),
    "three/core": ("three.core.js", {}),
    "three/addons/BufferGeometryUtils": ("BufferGeometryUtils.js", {}),
    "three/addons/SkeletonUtils": ("SkeletonUtils.js", {}),
    "three/addons/GLTFLoader": ("GLTFLoader.js", {"../utils/BufferGeometryUtils.js": "three/addons/BufferGeometryUtils",
                                                 "../utils/SkeletonUtils.js": "three/addons/SkeletonUtils"}),
    "three/addons/OrbitControls": ("OrbitControls.js", {}),
    "three/addons/MeshoptDecoder": ("meshopt_decoder.module.js", {}),
}
_UNITS_BY_SCALE = {0.001: "mm", 0.01: "cm", 1.0: "m"}


@dataclass(frozen=True)
class ReviewPage:
    """What :func:`write_review_page` wrote.

    Attributes
    ----------
    path : Path
    n_frames : int
    n_markers : int
        Markers shown (0 without a take).
    residual_rms : (F,) float64 or None
        Per-frame RMS distance between markers and driven surface points, in mesh units.
    file_bytes : int
    """

    path: Path
    n_frames: int
    n_markers: int
    residual_rms: np.ndarray | None
    file_bytes: int


def _import_map(names=None) -> dict:
    """The import map of ``data:`` URLs for the vendored modules ``names`` (default all of them)."""
    folder = resources.files("facedrive") / "export" / "three"
    imports = {}
    for name, (file, rewrites) in _MODULES.items():
        if names is not None and name not in names:
            continue
        text = (folder / file).read_text(encoding="utf-8")
        for old, new in rewrites.items():
            if f"'{old}'" not in text:
                raise FaceDriveError(f"vendored three.js: {file} no longer imports {old}; update export/review.py")
            text = text.replace(f"'{old}'", f"'{new}'")
        imports[name] = "data:text/javascript;base64," + base64.b64encode(text.encode("utf-8")).decode("ascii")
    return {"imports": imports}


def _markers_on_mesh(animation, take_path, map_path, units: str, mesh, prepare):
    """Retargeted take markers and driven surface points per frame, (F, m, 3) each, mesh units.

    The markers are prepared by ``prepare``: the preparation the take was animated with.
    """
    from ..mesh import Mesh
    from ..motion import SurfacePoint, read_marker_map, read_take

    take = read_take(take_path)
    mapping = read_marker_map(map_path)
    frames = animation.file_frames
    n = frames.shape[1]
    if take.n_frames != len(frames):
        raise FaceDriveError(f"--take {take_path}: has {take.n_frames} frames, the GLB {len(frames)}")
    if mesh is None:
        # surface points name the mesh's own polygons, which the GLB (triangulated, split at UV seams) does not keep
        if any(isinstance(v, SurfacePoint) for v in mapping.values()):
            raise FaceDriveError(f"--map {map_path}: binds markers to surface points (as facedrive register writes "
                                 f"maps); give --mesh with the mesh the take was animated on")
        # for a map of vertices the GLB's own triangles serve, seam copies folded back onto their file vertex
        file_vertex = np.arange(len(animation.positions))
        if animation.seam_vertices is not None and len(animation.seam_vertices):
            file_vertex[n:] = animation.seam_vertices
        mesh = Mesh(animation.positions[:n], file_vertex[animation.triangles])
    elif mesh.n_vertices != n:
        raise FaceDriveError(f"--mesh: has {mesh.n_vertices} vertices, the GLB's frames {n}; give the mesh the take "
                             f"was animated on")
    prepared = prepare(mesh, take, mapping, units)
    return prepared.positions, prepared.binding.points(frames)


def write_review_page(path, glb, *, take=None, marker_map=None, prepare=None, mesh=None,
                      title: str | None = None, progress=None) -> ReviewPage:
    """Write one self-contained HTML page that plays a GLB animation.

    Parameters
    ----------
    path : str or Path
        Output page ending in ``.html``; written atomically.
    glb : str or Path
        A GLB written by :func:`facedrive.export.write_glb` (or any morph-target GLB).
    take, marker_map : str or Path, optional
        The take the GLB was driven from and its marker map: the page then shows markers,
        driven surface points and the per-frame residual.
    prepare : callable
        With ``take``: ``prepare(mesh, take, mapping, units) -> PreparedTake`` (``units``:
        the GLB's), the preparation the take was animated with; ``facedrive view`` passes
        :func:`facedrive.animate.prepare_take` with the take's
        :class:`~facedrive.animate.TakePreparation` (this module stays below the pipeline).
    mesh : Mesh, optional
        The mesh the take was animated on; needed when the map binds markers to surface
        points (``facedrive register`` maps), whose polygons the GLB does not keep.
    title : str, optional
        Page title; default the GLB's file name.
    progress : callable, optional
        ``progress(label, done, total)``.

    Returns
    -------
    ReviewPage

    Raises
    ------
    FaceDriveError
        On a wrong suffix, an unreadable GLB, or a take that does not fit the GLB.

    Examples
    --------
    >>> from facedrive.export import write_review_page
    >>> write_review_page("/tmp/tri.html", "/tmp/tri.glb").n_frames  # doctest: +SKIP
    5
    """
    path, glb = Path(path), Path(glb)
    if path.suffix.lower() not in (".html", ".htm"):
        raise FaceDriveError(f"-o {path}: a review page must end in .html")
    if (take is None) != (marker_map is None):
        raise FaceDriveError("--take and --map: give both (the markers need the take and its map) or neither")
    if take is not None and not callable(prepare):
        raise FaceDriveError("prepare: the markers of a take need the preparation it was animated with, "
                             "prepare(mesh, take, mapping, units) (facedrive.animate.prepare_take)")
    animation = read_glb(glb)
    data = glb.read_bytes()
    document = json.loads(data[20 : 20 + int.from_bytes(data[12:16], "little")])
    scale = float(document["meshes"][0].get("extras", {}).get("facedrive", {}).get("metersPerUnit", 1.0))
    units = _UNITS_BY_SCALE.get(scale, "m")
    frame_rate = 1.0 / float(np.diff(animation.times).mean()) if len(animation.times) > 1 else 30.0
    payload = {"glb": base64.b64encode(data).decode("ascii"), "frameRate": frame_rate,
               "nFrames": int(len(animation.times)), "metersPerUnit": scale, "units": units,
               "title": title or glb.name, "markers": None, "surface": None, "residual": None}
    residual = None
    n_markers = 0
    if take is not None:
        if progress is not None:
            progress("review: markers", 0, 2)
        markers, surface = _markers_on_mesh(animation, take, marker_map, units,
                                           None if mesh is None else as_mesh(mesh, name="mesh"), prepare)
        distance = np.linalg.norm(markers - surface, axis=2)
        finite = np.isfinite(distance)
        residual = np.sqrt(np.where(finite, distance**2, 0.0).sum(axis=1) / np.maximum(finite.sum(axis=1), 1))
        n_markers = markers.shape[1]
        # scene coordinates are metres (the GLB node's scale); missing markers are NaN -> null
        payload["markers"] = _json_array(markers * scale)
        payload["surface"] = _json_array(surface * scale)
        payload["residual"] = _json_array(residual)
    if progress is not None:
        progress("review: page", 1, 2)
    # NaN is not JSON: missing values are None (null) in the data, never patched into the text
    page = three_page("review.html", payload, payload["title"])
    atomic_write(path, lambda tmp: tmp.write_text(page, encoding="utf-8"))
    if progress is not None:
        progress("review: page", 2, 2)
    return ReviewPage(path, int(len(animation.times)), n_markers, residual, path.stat().st_size)


def three_page(template: str, payload: dict, title: str, modules=None) -> str:
    """A page of ``facedrive/export`` with three.js, its data and its title filled in, escaped.

    The one way a page is made (``facedrive view``'s review page, ``facedrive landmarks
    --pick``'s picker): the vendored three.js modules ``modules`` (default all) as an
    import map of ``data:`` URLs, ``payload`` as JSON safe in a ``<script>`` element
    (:func:`script_json`), ``title`` HTML-escaped, the three.js licence, in one pass
    (:func:`build_page`).

    Parameters
    ----------
    template : str
        ``review.html`` or ``picker.html``.
    payload : dict
        JSON-serialisable (no NaN: give missing values as None).
    title : str
    modules : sequence of str, optional
        Bare module names of the import map (``"three"``, ``"three/addons/OrbitControls"``...).

    Returns
    -------
    str

    Examples
    --------
    >>> page = three_page("picker.html", {"title": "</script>"}, "</script>", ["three"])
    >>> "<title>&lt;/script&gt; - facedrive landmarks</title>" in page
    True
    """
    licence = (resources.files("facedrive") / "export" / "three" / "LICENSE").read_text(encoding="utf-8")
    return build_page({"IMPORT_MAP": script_json(_import_map(modules)), "DATA": script_json(payload),
                       "TITLE": _html_escape(title), "THREE_LICENSE": _html_escape(licence)}, template)


def _json_array(values: np.ndarray) -> list:
    """Nested lists rounded to 6 decimals, with None (JSON null) where a value is missing or not finite."""
    rounded = np.round(values, 6).astype(object)
    rounded[~np.isfinite(values)] = None
    return rounded.tolist()


# what a JSON text must not hold raw inside an HTML <script> element: "</script" or "<!--" would end or confuse
# the element, "&" starts a character reference in some contexts, U+2028/9 end a line in older JavaScript
_SCRIPT_UNSAFE = str.maketrans({"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028",
                                "\u2029": "\\u2029"})
_PLACEHOLDER = re.compile(r"__([A-Z][A-Z_]*[A-Z])__")


def script_json(value) -> str:
    """``value`` as JSON text that is safe inside an HTML ``<script>`` element.

    The characters that could end or confuse the element (``<``, ``>``, ``&``) and the
    two that end a line in older JavaScript (U+2028, U+2029) are written as ``\\uXXXX``
    escapes, which ``JSON.parse`` reads back as the same characters. NaN and infinity are
    refused (they are not JSON).

    Parameters
    ----------
    value : JSON-serialisable

    Returns
    -------
    str

    Examples
    --------
    >>> script_json({"title": "x</script><!--.glb"})
    '{"title": "x\\\\u003c/script\\\\u003e\\\\u003c!--.glb"}'
    """
    return json.dumps(value, allow_nan=False).translate(_SCRIPT_UNSAFE)


def build_page(parts: dict, template: str = "review.html") -> str:
    """A page template with each ``__NAME__`` placeholder replaced by ``parts[NAME]``, in one pass.

    Replacement text is never scanned again, so a part (a file name, the licence, the data)
    that happens to contain ``__DATA__`` or ``__TITLE__`` stays as it is. Each part must
    already be escaped for where it goes (:func:`script_json` inside a script element,
    HTML escaping in text).

    Parameters
    ----------
    parts : dict of str -> str
        Every placeholder of the template by name.
    template : str
        A page of ``facedrive/export``: ``review.html`` (``facedrive view``) or
        ``picker.html`` (``facedrive landmarks --pick``).

    Returns
    -------
    str

    Examples
    --------
    >>> page = build_page({"IMPORT_MAP": "{}", "DATA": "{}", "TITLE": "__DATA__.glb", "THREE_LICENSE": "MIT"})
    >>> "<title>__DATA__.glb - facedrive review</title>" in page
    True
    """
    text = (resources.files("facedrive") / "export" / template).read_text(encoding="utf-8")
    missing = set(_PLACEHOLDER.findall(text)) ^ set(parts)
    if missing:
        raise FaceDriveError(f"{template} and its writer disagree on the placeholders {sorted(missing)}")
    return _PLACEHOLDER.sub(lambda match: parts[match.group(1)], text)


def _html_escape(text: str) -> str:
    """Text for an HTML element's content or a quoted attribute."""
    return html.escape(text, quote=True)
