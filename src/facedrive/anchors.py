"""Anchors: vertices held at rest while the face is driven, chosen where no marker reaches.

A capture's markers cover the front of the face; the back of the head, the neck and the
ears carry none. SSLPA extrapolates into such regions, so the driven neck edge drifts (by
about 1 cm on the sample head). The automatic policy: vertices geodesically farther from
every marker than a couple of the layout's own marker spacings are held at rest, a few
dozen of them spread by farthest-point sampling. Every command that drives a mesh
(``drive``, ``animate``, ``evaluate``, ``batch``) uses it by default (``--anchors auto``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .errors import FaceDriveError, positive_int, positive_number, vertex_indices
from .geodesic import heat_distance
from .mesh import Mesh, as_mesh

__all__ = ["AnchorChoice", "auto_anchors", "resolve_anchors", "ANCHORS_AUTO", "ANCHORS_NONE"]

#: ``anchors=`` / ``--anchors`` values besides a vertex list: choose them, or use none.
ANCHORS_AUTO, ANCHORS_NONE = "auto", "none"


@dataclass(frozen=True)
class AnchorChoice:
    """What :func:`auto_anchors` chose.

    Attributes
    ----------
    vertices : (a,) int64
    radius : float
        Geodesic distance from every marker beyond which vertices may be anchors (mesh units).
    far_fraction : float
        Fraction of the mesh's vertices beyond ``radius`` (0 when the markers cover it).
    """

    vertices: np.ndarray
    radius: float
    far_fraction: float

    def __str__(self) -> str:
        return (f"anchors (auto): {len(self.vertices)} vertices farther than {self.radius:.3g} mesh units "
                f"(geodesic) from every marker, {100 * self.far_fraction:.0f}% of the mesh lies there")


def auto_anchors(mesh, marker_vertices, *, radius_factor: float = 2.5, count: int | None = None,
                 min_far_fraction: float = 0.05) -> AnchorChoice:
    """Anchors for a mesh without a blendshape model: vertices far from every marker.

    The radius is ``radius_factor`` times the markers' median nearest-neighbour spacing
    (the marker layout's own scale): motion does not reach farther from the layout than a
    couple of marker spacings in a real face, so vertices beyond it (the back of the head,
    the neck, the ears) are held at rest. ``count`` of them are spread by farthest-point
    sampling; the geodesic distance is the heat method on the triangulated mesh
    (:mod:`facedrive.geodesic`).

    Parameters
    ----------
    mesh : Mesh
    marker_vertices : (m,) int
        The markers' vertices (or the heaviest corners of their surface points).
    radius_factor : float
    count : int, optional
        Anchors to keep (default: as many as markers, within 16..64: enough to pin a region,
        few enough not to stiffen the system).
    min_far_fraction : float
        When less than this fraction of the vertices lies beyond the radius, the markers
        cover the mesh and no anchor is chosen.

    Returns
    -------
    AnchorChoice

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> choice = auto_anchors(model.mesh(), model.landmarks)
    >>> len(choice.vertices) >= 16 and choice.far_fraction > 0.2
    True
    """
    from .datasets.sampling import farthest_point_sample

    mesh = as_mesh(mesh)
    markers = np.unique(np.asarray(marker_vertices, dtype=np.int64))
    if markers.size < 2 or markers.min() < 0 or markers.max() >= mesh.n_vertices:
        raise FaceDriveError(f"marker_vertices: expected at least two indices in 0..{mesh.n_vertices - 1}")
    radius_factor = positive_number(radius_factor, "radius_factor")
    vertices = mesh.vertices
    spacing = float(np.median(cKDTree(vertices[markers]).query(vertices[markers], k=2)[0][:, 1]))
    radius = radius_factor * spacing
    distance = heat_distance(vertices, mesh.triangles(), markers)
    far = np.flatnonzero(distance > radius)
    far_fraction = len(far) / mesh.n_vertices
    if far_fraction < min_far_fraction or len(far) == 0:
        return AnchorChoice(np.zeros(0, np.int64), radius, far_fraction)
    count = int(np.clip(len(markers), 16, 64)) if count is None else positive_int(count, "count")
    picked = farthest_point_sample(vertices, far, markers, min(count, len(far)))
    return AnchorChoice(np.sort(picked), radius, far_fraction)


def resolve_anchors(mesh: Mesh, anchors, marker_vertices, report=None) -> np.ndarray:
    """The anchor vertices ``anchors`` asks for: ``"auto"``, ``"none"`` / None, or vertex indices.

    Parameters
    ----------
    mesh : Mesh
    anchors : "auto", "none", None, (a,) int array or Path
        A Path is a vertex list file (text, CSV or JSON, as ``--markers``).
    marker_vertices : (m,) int
        The markers' vertices: never anchors.
    report : callable, optional
        ``report(text)`` with the automatic choice.

    Returns
    -------
    (a,) int64

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> len(resolve_anchors(model.mesh(), "none", model.landmarks))
    0
    """
    if anchors is None or (isinstance(anchors, str) and anchors == ANCHORS_NONE):
        return np.zeros(0, dtype=np.int64)
    if isinstance(anchors, str):
        if anchors != ANCHORS_AUTO:
            raise FaceDriveError(f"anchors: expected {ANCHORS_AUTO!r}, {ANCHORS_NONE!r} or vertex indices, "
                                 f"got {anchors!r}")
        choice = auto_anchors(mesh, marker_vertices)
        if report is not None:
            report(str(choice))
        return np.setdiff1d(choice.vertices, marker_vertices)
    if isinstance(anchors, os.PathLike):
        from .datasets.features import load_feature_file

        anchors = load_feature_file(anchors, mesh.n_vertices)[0]
    found = vertex_indices(anchors, mesh.n_vertices, "anchors", allow_empty=True)
    both = np.intersect1d(found, marker_vertices)
    if len(both):
        raise FaceDriveError(f"anchors: vertex {int(both[0])} is also a marker; a vertex is one or the other")
    return found
