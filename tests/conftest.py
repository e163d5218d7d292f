"""Shared fixtures: small meshes built in code, the bundled face, and the ICT folder."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    # the suite runs on one worker a core (pytest -n auto): each worker's BLAS and the commands it starts get one
    # thread, since several threads a worker would oversubscribe the cores (OpenBLAS spins while it waits)
    for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_variable] = "1"
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def pytest_collection_modifyitems(config, items):
    """The tests marked slow first (stable otherwise): a long test started last would finish alone on one core."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker a core, at most 4 (each holds its own face models and drivers, about 1 GB)."""
    return max(1, min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1))

import facedrive as fd  # noqa: E402  (after the BLAS limits above)

from tests.helpers import ICT_DIR, quad_grid, tri_grid  # noqa: E402


@pytest.fixture
def grid() -> fd.Mesh:
    return quad_grid()


@pytest.fixture
def trigrid() -> fd.Mesh:
    return tri_grid()


@pytest.fixture(scope="session")
def face_model():
    from facedrive.datasets import load_face_model

    return load_face_model()


@pytest.fixture(scope="session")
def sparse_face_model():
    """The ICT model decimated to the paper's sparse face (620 vertices, every blendshape): for properties that
    need a real face's shapes but not its 11,248 vertices (cached on disk after the first run)."""
    from facedrive.datasets.resolutions import load_resolution

    return load_resolution("sparse")


@pytest.fixture
def ict_dir() -> Path:
    if not (ICT_DIR / "generic_neutral_mesh.obj").exists():
        pytest.skip(f"the ICT-FaceKit folder {ICT_DIR} is not present")
    return ICT_DIR
