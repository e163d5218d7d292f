"""Other versions of a head for testing what must not depend on one mesh: closed openings.

:func:`close_holes` caps a mesh's eye and mouth holes, to test landmark detection and
registration on heads whose eyes and mouth are closed (creases, not openings).
"""

from __future__ import annotations

import numpy as np

from ..errors import FaceDriveError
from ..mesh import Mesh, as_mesh, triangulate

__all__ = ["close_holes"]


def close_holes(mesh, *, keep_longest: bool = True) -> Mesh:
    """Cap every boundary loop by a fan of triangles to its centroid (a new vertex each).

    Parameters
    ----------
    mesh : Mesh
    keep_longest : bool
        Leave the longest loop open (by perimeter: a head's neck cut; the ICT mouth's
        inner loop has more vertices than its neck's).

    Returns
    -------
    Mesh
        The same vertices first, then one centroid per capped loop; the old faces first
        (padded with -1 as needed), then the caps' triangles, wound like the skin around
        them.

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> skin = load_face_model().mesh()                      # neck, two eyes and the mouth open
    >>> closed = close_holes(skin)
    >>> closed.n_vertices - skin.n_vertices                  # three holes capped
    3
    """
    import igl

    mesh = as_mesh(mesh)
    loops = sorted((np.asarray(loop) for loop in igl.boundary_loop_all(triangulate(mesh.faces))),
                   key=lambda loop: np.linalg.norm(mesh.vertices[loop] - mesh.vertices[np.roll(loop, -1)], axis=1).sum())
    if keep_longest:
        loops = loops[:-1]
    if not loops:
        raise FaceDriveError(f"{mesh.source}: no hole to close")
    width = max(mesh.faces.shape[1], 3)
    faces = [np.pad(mesh.faces, ((0, 0), (0, width - mesh.faces.shape[1])), constant_values=-1)]
    centres = np.stack([mesh.vertices[loop].mean(axis=0) for loop in loops])
    for k, loop in enumerate(loops):  # a few loops
        # libigl orders a loop so that the skin's faces wind with it: the cap winds against it, as its neighbour
        fan = np.stack([np.roll(loop, -1), loop, np.full(len(loop), mesh.n_vertices + k)], axis=1)
        faces.append(np.pad(fan, ((0, 0), (0, width - 3)), constant_values=-1))
    return Mesh(np.concatenate([mesh.vertices, centres]), np.concatenate(faces), source=f"{mesh.source} (closed)")
