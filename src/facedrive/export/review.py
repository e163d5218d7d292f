"""A self-contained review page for a driven take: ``facedrive view OUT.glb``.

One HTML file, no network needed: three.js r187 (MIT, vendored in ``facedrive/export/three``
with its licence) is embedded through an import map of ``data:`` URLs, and the GLB itself as
base64. The page plays the morph-target animation with a timeline scrubber, and with the take
and its marker map also shows, per frame, the markers (the take's markers stabilised and
retargeted onto the mesh, as ``facedrive animate`` does with its defaults) and the driven
surface points (the mapped vertices of the animated mesh), and plots the per-frame residual
between them (RMS distance in mesh units) with a cursor at the current time.

With a cleaning (``facedrive view --clean``, or ``--cleaning REPORT.json`` from ``facedrive
clean``) the page also shows what the cleaning did and how far the face can be trusted:

* each marker's leave-one-out residual over time (mm; the marker chosen in a list or by an
  event), with the frames the cleaning repaired shaded;
* the events (swap, spike, slip, gap, relabelled) as a list: a click shows the event's
  first frame and selects its marker;
* repaired samples drawn in another colour than measured ones, at the frames they are
  repaired;
* the per-marker leave-one-out RMS spread over the surface as vertex colours
  (:func:`surface_spread`: Gaussian weights of the geodesic distance, the layout's own
  marker spacing as the width; grey beyond the reach of every marker, where the anchors
  hold the face).

For scripted checks the page exposes ``window.facedrive`` (``ready``, ``setTime(s)``,
``play()``, ``pause()``, ``time()``, ``frame()``, ``duration``; with a cleaning also
``events``, ``gotoEvent(i)``, ``selectMarker(name)``, ``selectedMarker()``) and reads
``#t=SECONDS`` (show that time, paused), ``#event=I`` (show event I) or ``#play`` from its URL.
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

__all__ = ["ReviewPage", "write_review_page", "script_json", "build_page", "three_page", "surface_spread",
           "cleaning_events", "THREE_VERSION"]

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
# the reach of a marker over the surface, in the layout's marker spacings: the anchors' radius factor (anchors.py),
# beyond which motion is held at rest rather than measured
_REACH_SPACINGS = 2.5
_SPREAD_ENTRIES = 4_000_000  # (markers, vertices) distances held at once
_EVENT_FIELDS = {"marker": str, "kind": str, "start": int, "end": int, "partner": str, "size_mm": float,
                 "confidence": float, "expected_error_mm": float}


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
    loo_residual_mm : (F, m) float64 or None
        With a cleaning: each marker's leave-one-out residual per frame (mm on the mesh),
        NaN where the marker is missing or cannot be predicted.
    repaired : (F, m) bool or None
        With a cleaning: the samples its events repaired.
    n_events : int
    """

    path: Path
    n_frames: int
    n_markers: int
    residual_rms: np.ndarray | None
    file_bytes: int
    loo_residual_mm: np.ndarray | None = None
    repaired: np.ndarray | None = None
    n_events: int = 0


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
    """The take prepared on the mesh (its markers retargeted, (F, m, 3) in mesh units) and the mesh.

    The markers are prepared by ``prepare``: the preparation the take was animated with.
    ``take_path`` is a motion file or a :class:`~facedrive.motion.Take` (a take cleaned in memory).
    """
    from ..mesh import Mesh
    from ..motion import SurfacePoint, Take, read_marker_map, read_take

    take = take_path if isinstance(take_path, Take) else read_take(take_path)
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
    return prepare(mesh, take, mapping, units), mesh


def write_review_page(path, glb, *, take=None, marker_map=None, prepare=None, mesh=None,
                      title: str | None = None, cleaning=None, predict=None, cleaning_name: str = "cleaning",
                      progress=None) -> ReviewPage:
    """Write one self-contained HTML page that plays a GLB animation.

    Parameters
    ----------
    path : str or Path
        Output page ending in ``.html``; written atomically.
    glb : str or Path
        A GLB written by :func:`facedrive.export.write_glb` (or any morph-target GLB).
    take, marker_map : str or Path, optional
        The take the GLB was driven from (a motion file, or a
        :class:`~facedrive.motion.Take`, such as a take cleaned in memory) and its marker map:
        the page then shows markers, driven surface points and the per-frame residual.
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
    cleaning : dict or callable, optional
        With ``take``: a cleaning report (:meth:`facedrive.clean.CleanResult.report`, or the
        JSON ``facedrive clean --report`` writes) of that take; its events are checked
        (:func:`cleaning_events`) and shown with the leave-one-out residuals. A callable is
        called once ``prepare`` has run and returns the report (``facedrive view --clean``
        cleans the take inside ``prepare``, on the mesh it is shown on).
    predict : callable
        With ``cleaning``: ``predict(prepared) -> (F, m, 3)``, each marker's leave-one-out
        prediction in the prepared take's frame (``facedrive view`` passes
        :class:`facedrive.loo.LeaveOneOut` of the take's SSLPA driver, as ``facedrive clean``
        sets it up).
    cleaning_name : str
        Names the cleaning report in errors (``--cleaning REPORT.json``).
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
    if cleaning is not None and (take is None or not callable(predict)):
        raise FaceDriveError("cleaning: shown on the take it cleaned; give take, marker_map and predict(prepared) "
                             "(the leave-one-out predictions)")
    animation = read_glb(glb)
    data = glb.read_bytes()
    document = json.loads(data[20 : 20 + int.from_bytes(data[12:16], "little")])
    scale = float(document["meshes"][0].get("extras", {}).get("facedrive", {}).get("metersPerUnit", 1.0))
    units = _UNITS_BY_SCALE.get(scale, "m")
    frame_rate = 1.0 / float(np.diff(animation.times).mean()) if len(animation.times) > 1 else 30.0
    payload = {"glb": base64.b64encode(data).decode("ascii"), "frameRate": frame_rate,
               "nFrames": int(len(animation.times)), "metersPerUnit": scale, "units": units,
               "title": title or glb.name, "markers": None, "surface": None, "residual": None, "cleaning": None}
    residual = loo_mm = repaired = None
    n_markers = n_events = 0
    if take is not None:
        if progress is not None:
            progress("review: markers", 0, 2)
        prepared, review_mesh = _markers_on_mesh(animation, take, marker_map, units,
                                                 None if mesh is None else as_mesh(mesh, name="mesh"), prepare)
        markers, surface = prepared.positions, prepared.binding.points(animation.file_frames)
        distance = np.linalg.norm(markers - surface, axis=2)
        finite = np.isfinite(distance)
        residual = np.sqrt(np.where(finite, distance**2, 0.0).sum(axis=1) / np.maximum(finite.sum(axis=1), 1))
        n_markers = markers.shape[1]
        # scene coordinates are metres (the GLB node's scale); missing markers are NaN -> null
        payload["markers"] = _json_array(markers * scale)
        payload["surface"] = _json_array(surface * scale)
        payload["residual"] = _json_array(residual)
        if cleaning is not None:
            if progress is not None:
                progress("review: cleaning", 1, 3)
            if callable(cleaning):  # a cleaning made by prepare (facedrive view --clean)
                cleaning = cleaning()
            shown, loo_mm, repaired = _cleaning_payload(cleaning, prepared, review_mesh, predict, scale, animation,
                                                         cleaning_name)
            payload["cleaning"] = shown
            n_events = len(shown["events"])
    if progress is not None:
        progress("review: page", 1, 2)
    # NaN is not JSON: missing values are None (null) in the data, never patched into the text
    page = three_page("review.html", payload, payload["title"])
    atomic_write(path, lambda tmp: tmp.write_text(page, encoding="utf-8"))
    if progress is not None:
        progress("review: page", 2, 2)
    return ReviewPage(path, int(len(animation.times)), n_markers, residual, path.stat().st_size, loo_mm, repaired,
                      n_events)


def cleaning_events(report, names, n_frames: int, *, where: str = "cleaning") -> list[dict]:
    """The events of a cleaning report, checked against the take they are shown on.

    Parameters
    ----------
    report : dict
        ``{"events": [{"marker", "kind", "start", "end", "partner"?, "size_mm",
        "confidence", "expected_error_mm"?}, ...], ...}``, as ``facedrive clean --report``
        writes it; other keys and other event fields are ignored.
    names : list of str
        The take's mapped markers.
    n_frames : int
    where : str
        Names the report in errors (``--cleaning PATH``).

    Returns
    -------
    list of dict
        Each event with only the known fields, of their types; ``end`` inclusive.

    Raises
    ------
    FaceDriveError
        On an event of an unknown kind, a marker not in ``names`` or frames outside the take.

    Examples
    --------
    >>> cleaning_events({"events": [{"marker": "a", "kind": "spike", "start": 3, "end": 4, "size_mm": 9.5,
    ...                              "confidence": 1.0}]}, ["a", "b"], 10)
    [{'marker': 'a', 'kind': 'spike', 'start': 3, 'end': 4, 'size_mm': 9.5, 'confidence': 1.0}]
    """
    from ..clean import EVENT_KINDS

    if not isinstance(report, dict) or not isinstance(report.get("events"), list):
        raise FaceDriveError(f"{where}: expected a cleaning report, a JSON object with a list of \"events\" "
                             f"(facedrive clean --report)")
    known = set(names)
    events = []
    for i, event in enumerate(report["events"]):
        if not isinstance(event, dict):
            raise FaceDriveError(f"{where}: event {i} is not an object")
        checked = {}
        for key, kind in _EVENT_FIELDS.items():
            if key not in event:
                continue
            value = event[key]
            number = kind is not str and isinstance(value, (int, float)) and not isinstance(value, bool)
            if kind is str and not isinstance(value, str) or kind is not str and not number:
                what = {str: "text", int: "a frame number", float: "a number"}[kind]
                raise FaceDriveError(f"{where}: event {i}: {key} must be {what}, got {str(value)[:40]!r}")
            if kind is int and value != int(value):
                raise FaceDriveError(f"{where}: event {i}: {key} must be a frame number, got {value!r}")
            if kind is float and not np.isfinite(value):
                raise FaceDriveError(f"{where}: event {i}: {key} must be finite, got {value!r}")
            checked[key] = kind(value)
        for key in ("marker", "kind", "start", "end"):
            if key not in checked:
                raise FaceDriveError(f"{where}: event {i} has no {key}")
        if checked["kind"] not in EVENT_KINDS:
            raise FaceDriveError(f"{where}: event {i}: unknown kind {checked['kind']!r:.40}; expected one of "
                                 f"{', '.join(EVENT_KINDS)}")
        for key in ("marker", "partner"):
            if key in checked and checked[key] not in known:
                raise FaceDriveError(f"{where}: event {i}: {key} {checked[key]!r:.60} is not a marker of the map; "
                                     f"was the report written for this take?")
        if not 0 <= checked["start"] <= checked["end"] < n_frames:
            raise FaceDriveError(f"{where}: event {i}: frames {checked['start']}..{checked['end']} are not in the "
                                 f"take's 0..{n_frames - 1}; was the report written for this take?")
        events.append(checked)
    return events


def _repaired_samples(events: list[dict], names: list, n_frames: int) -> np.ndarray:
    """(F, m) bool: the samples the events repaired (a swap's both markers)."""
    column = {name: j for j, name in enumerate(names)}
    repaired = np.zeros((n_frames, len(names)), dtype=bool)
    for event in events:
        for key in ("marker", "partner"):
            if key in event:
                repaired[event["start"] : event["end"] + 1, column[event[key]]] = True
    return repaired


def surface_spread(mesh, marker_vertices, values) -> np.ndarray:
    """Per-marker values spread over the surface: Gaussian weights of the geodesic distance.

    ``out_v = sum_j w_vj values_j / sum_j w_vj`` with ``w_vj = exp(-d_vj^2 / (2 h^2))``,
    ``d`` the distance along the mesh's edges (Dijkstra from each marker, bounded by the
    reach below: the geodesic within about a tenth, and exact about what is far, where one
    heat-method solve from a single source is not) and ``h`` the layout's median
    nearest-neighbour marker spacing: a weighted mean, so the field stays within the
    markers' values and meets each marker's value where markers are sparse. Vertices
    farther than 2.5 spacings from every marker (the anchors' reach,
    :func:`facedrive.anchors.auto_anchors`) get NaN: no marker measures them.

    Parameters
    ----------
    mesh : Mesh
    marker_vertices : (m,) int
        Each marker's vertex.
    values : (m,) float
        NaN for a marker without a value (left out of the weights).

    Returns
    -------
    (N,) float64

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> field = surface_spread(model.mesh(), model.landmarks, np.linspace(1.0, 2.0, len(model.landmarks)))
    >>> bool(np.nanmin(field) >= 1.0 and np.nanmax(field) <= 2.0 and np.isnan(field).any())
    True
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    mesh = as_mesh(mesh, name="mesh")
    vertices = np.asarray(marker_vertices, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    if vertices.shape != values.shape or vertices.ndim != 1:
        raise FaceDriveError(f"values: expected one per marker ({len(vertices)}), got shape {values.shape}")
    known = np.isfinite(values)
    field = np.full(mesh.n_vertices, np.nan)
    if known.sum() < 2:
        return field
    points = mesh.vertices[vertices[known]]
    spacing = float(np.median(cKDTree(points).query(points, k=2)[0][:, 1]))
    if not spacing > 0:
        return field
    triangles = mesh.triangles()
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    lengths = np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]], axis=1)
    graph = sp.csr_matrix((lengths, (edges[:, 0], edges[:, 1])), shape=(mesh.n_vertices, mesh.n_vertices))
    reach = _REACH_SPACINGS * spacing
    total, weighted = np.zeros(mesh.n_vertices), np.zeros(mesh.n_vertices)
    nearest = np.full(mesh.n_vertices, np.inf)
    sources, targets = vertices[known], values[known]
    step = max(1, int(_SPREAD_ENTRIES // mesh.n_vertices))  # markers at once: bounds the (markers, N) distances
    for start in range(0, len(sources), step):
        distance = dijkstra(graph, directed=False, indices=sources[start : start + step], limit=reach)
        weights = np.exp(-0.5 * (distance / spacing) ** 2)  # 0 beyond the reach (inf)
        total += weights.sum(axis=0)
        weighted += weights.T @ targets[start : start + step]
        nearest = np.minimum(nearest, distance.min(axis=0))
    reached = (nearest <= reach) & (total > 0)
    field[reached] = weighted[reached] / total[reached]
    return field


def _cleaning_payload(cleaning, prepared, mesh, predict, scale: float, animation, where: str):
    """The page's cleaning data, the (F, m) leave-one-out residuals (mm) and the repaired samples."""
    names = list(prepared.binding.names)
    n_frames = prepared.positions.shape[0]
    events = cleaning_events(cleaning, names, n_frames, where=where)
    repaired = _repaired_samples(events, names, n_frames)
    positions = prepared.positions
    predicted = np.asarray(predict(prepared), dtype=np.float64)
    if predicted.shape != positions.shape:
        raise FaceDriveError(f"predict: returned shape {predicted.shape}, the prepared take's markers are "
                             f"{positions.shape}")
    mm = scale * 1000.0  # mm per mesh unit (the GLB's metres per unit)
    loo_mm = np.linalg.norm(positions - predicted, axis=2) * mm
    with np.errstate(invalid="ignore"):
        seen = np.isfinite(loo_mm)
        marker_rms = np.where(seen.any(axis=0), np.sqrt(np.where(seen, loo_mm**2, 0.0).sum(axis=0)
                                                          / np.maximum(seen.sum(axis=0), 1)), np.nan)
    field = surface_spread(mesh, prepared.binding.vertices, marker_rms)
    file_vertex = np.arange(len(animation.positions))
    n = mesh.n_vertices
    if animation.seam_vertices is not None and len(animation.seam_vertices):
        file_vertex[n:] = animation.seam_vertices
    ranges = [[[a, b] for a, b in _true_runs(repaired[:, j])] for j in range(len(names))]
    shown = {"names": names, "events": events, "residual": _json_array(np.round(loo_mm, 4)), "repaired": ranges,
             "markerRms": _json_array(marker_rms), "face": _json_array(field[file_vertex])}
    return shown, loo_mm, repaired


def _true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, end inclusive) of the True runs of a 1-D mask."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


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
