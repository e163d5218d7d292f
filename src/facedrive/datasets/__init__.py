"""Datasets: the ICT-FaceKit face model (bundled subset or the full model), decimated and subdivided."""

from .features import (
    MANUAL_COUNTS,
    load_feature_file,
    manual_features,
    manual_plus_random,
    manual_points,
    map_points_to_mesh,
    random_features,
)
from .ict import PRESETS, FaceModel, FacePair, load_face_model, sample_pair, sample_pairs, static_vertices
from .sampling import farthest_point_sample
from .subdivided import SubdividedHead, subdivided_head
from .resolutions import (
    RESOLUTIONS,
    Decimation,
    check_triangle_mesh,
    decimate_face_model,
    load_decimation,
    load_resolution,
)

__all__ = [
    "PRESETS", "FaceModel", "FacePair", "load_face_model", "sample_pair", "sample_pairs",
    "RESOLUTIONS", "Decimation", "check_triangle_mesh", "decimate_face_model", "load_decimation",
    "load_resolution",
    "MANUAL_COUNTS", "load_feature_file", "manual_features", "manual_plus_random", "manual_points",
    "map_points_to_mesh", "random_features", "static_vertices", "farthest_point_sample",
    "SubdividedHead", "subdivided_head",
]
