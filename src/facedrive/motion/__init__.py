"""Motion capture in: takes, marker maps, gaps, head stabilisation, retargeting, synthetic takes.

The path from a mocap take to the face driver's input:

1. :func:`read_take` a C3D / TRC / CSV / NPY / NPZ file into a :class:`Take` (NaN = missing);
   :meth:`Take.to_units` / :meth:`Take.to_up_axis` to the mesh's conventions.
2. :func:`read_marker_map` and :func:`resolve_marker_map`: which marker drives which vertex
   or surface point; :func:`facedrive.register.register_markers` makes the map.
3. :func:`gap_report`: where markers are missing for too long.
4. :func:`stabilise`: remove the rigid head motion (batched Kabsch on stable markers);
   :func:`repose` puts it back on the driven meshes.
5. :class:`Retargeter`: carry the actor's marker displacements onto the mesh's feature vertices.

:func:`synthesize_take` makes takes with ground truth from the ICT face model;
:func:`load_bundled_take` is the one shipped with the package.
"""

from .io import TAKE_SUFFIXES, UNITS, Take, read_take, write_c3d, write_csv, write_take, write_trc
from .frames import parse_frame_range
from .gaps import Gap, GapReport, gap_report
from .markers import (MarkerBinding, SurfacePoint, read_index_file, read_marker_map, resolve_marker_map,
                      write_marker_map)
from .retarget import SCALINGS, Retargeter, neutral_pose
from .stabilise import DEFAULT_STABLE_MARKERS, Stabilisation, repose, rigid_fit, similarity_fit, stabilise
from .synthetic import MarkerSet, SyntheticTake, default_marker_set, load_bundled_take, synthesize_take

__all__ = [
    "parse_frame_range",
    "Take",
    "read_take",
    "write_take",
    "write_c3d",
    "write_trc",
    "write_csv",
    "TAKE_SUFFIXES",
    "UNITS",
    "read_index_file",
    "read_marker_map",
    "SurfacePoint",
    "MarkerBinding",
    "write_marker_map",
    "resolve_marker_map",
    "Gap",
    "GapReport",
    "gap_report",
    "DEFAULT_STABLE_MARKERS",
    "rigid_fit",
    "similarity_fit",
    "Stabilisation",
    "stabilise",
    "repose",
    "Retargeter",
    "neutral_pose",
    "SCALINGS",
    "MarkerSet",
    "default_marker_set",
    "SyntheticTake",
    "synthesize_take",
    "load_bundled_take",
]
