"""facedrive: drive a neutral 3D face mesh from sparse motion data by semi-supervised
local patch alignment (SSLPA; Zhang et al., Pattern Recognition 57, 2016).

The pipeline, one module a stage::

    mesh.py            mesh in / out, file order kept             load_mesh, save_mesh, Mesh
    patches.py         local patches from connectivity            make_patches
    local_matrices.py  LLE (eq. 21-24) and LTSA (eq. 25-30) L_i   lle_patch_matrices, ltsa_patch_matrices
    alignment.py       global alignment matrix (eq. 12-14)        alignment_matrix
    solve.py           factored semi-supervised solve (eq. 16-20) FaceDriver, rms
    factor.py          the one sparse SPD Cholesky (CHOLMOD ...)  Factor
    surface_points.py  markers on polygons with corner weights     SurfacePoints

Around them: ``planning.py`` (plan_markers: where the markers go), ``prior.py`` (a learned
prior from example deformations), ``baselines/`` and ``drivers.py`` (make_driver: every
method behind one interface), ``datasets/`` (the ICT face model), ``motion/`` (mocap takes), ``animate.py``
(a whole take), ``export/`` (GLB, frames, pictures), ``bench/`` (the paper's experiments)
and ``cli.py``.
"""

from . import datasets
from .alignment import METHODS, alignment_matrix
from .drivers import driver_names, make_driver
from .errors import FaceDriveError
from .mesh import Mesh, load_mesh, save_mesh
from . import patches  # the module; calling it is the deprecated alias of make_patches
from .patches import PATCH_KINDS, Patches, make_patches
from .loo import LeaveOneOut, predict_left_out
from .planning import plan_markers
from .solve import FORMULATIONS, FaceDriver, rms
from .surface_points import SurfacePoints
from .tune import TuneResult, tune_driver

__version__ = "0.1.0"

__all__ = [
    "FaceDriveError",
    "FaceDriver",
    "FORMULATIONS",
    "LeaveOneOut",
    "METHODS",
    "Mesh",
    "PATCH_KINDS",
    "Patches",
    "alignment_matrix",
    "datasets",
    "driver_names",
    "make_driver",
    "load_mesh",
    "make_patches",
    "patches",
    "plan_markers",
    "predict_left_out",
    "rms",
    "save_mesh",
    "SurfacePoints",
    "TuneResult",
    "tune_driver",
]
