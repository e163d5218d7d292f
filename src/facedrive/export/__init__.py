"""Export: animations to glTF 2.0, USD, FBX (through Blender), mesh sequences and point caches; rig fits and
their Live Link Face curves; previews; validation."""

from .cache import RAW_HEADER_BYTES, SEQUENCE_SUFFIXES, read_point_cache
from .fbx import FbxReport, find_blender, write_fbx, write_morph_fbx
from .gltf import (GLB_ENCODINGS, GLB_MAX_ERROR_M, GLB_MAX_TARGETS, GlbAnimation, GlbReport, MorphBasis, morph_basis,
                   noise_scale, read_glb, vertex_normals, write_glb, write_morph_glb)
from .livelink import LIVE_LINK_FACE_COLUMNS, arkit_mapping, write_livelink_csv
from .picker import PickerPage, write_picker_page
from .preview import PREVIEW_SUFFIXES, preview_gif, preview_mp4
from .registry import OUTPUT_WRITERS, OutputWriter, open_frame_writer, output_writer, write_animation
from .review import ReviewPage, write_review_page
from .rig import Rig, RigFit, fit_rig, load_rig, write_weights_csv
from .render import VIEWS, Picture, contact_sheet, render_comparison, render_mesh
from .usd import USD_SUFFIXES, UsdReport, read_usd, usd_available, write_usd
from .stream import write_obj_sequence, write_point_cache
from .validate import find_gltf_validator, gltf_validator_available, validate_glb

__all__ = [
    "GLB_ENCODINGS",
    "GLB_MAX_TARGETS",
    "GLB_MAX_ERROR_M",
    "GlbAnimation",
    "GlbReport",
    "noise_scale",
    "read_glb",
    "vertex_normals",
    "write_glb",
    "write_morph_glb",
    "MorphBasis",
    "morph_basis",
    "FbxReport",
    "find_blender",
    "write_fbx",
    "write_morph_fbx",
    "LIVE_LINK_FACE_COLUMNS",
    "arkit_mapping",
    "write_livelink_csv",
    "RAW_HEADER_BYTES",
    "SEQUENCE_SUFFIXES",
    "read_point_cache",
    "write_obj_sequence",
    "write_point_cache",
    "OUTPUT_WRITERS",
    "OutputWriter",
    "open_frame_writer",
    "output_writer",
    "write_animation",
    "ReviewPage",
    "write_review_page",
    "PickerPage",
    "write_picker_page",
    "Rig",
    "RigFit",
    "fit_rig",
    "load_rig",
    "write_weights_csv",
    "VIEWS",
    "Picture",
    "render_mesh",
    "render_comparison",
    "contact_sheet",
    "PREVIEW_SUFFIXES",
    "preview_gif",
    "preview_mp4",
    "USD_SUFFIXES",
    "UsdReport",
    "read_usd",
    "usd_available",
    "write_usd",
    "find_gltf_validator",
    "gltf_validator_available",
    "validate_glb",
]
