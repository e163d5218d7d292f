"""A take's job: dataclasses with their constraints, manifest rows mapped by field name, checks before any work."""

from __future__ import annotations

from pathlib import Path

import pytest

import facedrive as fd
from facedrive.animate import TakePreparation
from facedrive.pipeline import OutputConfig, TakeInputs, job_from_fields
from facedrive.export.gltf import GLB_MAX_TARGETS


def test_a_row_maps_to_the_job_by_field_names():
    job = job_from_fields({"mesh": "m.obj", "take": "t.c3d", "map": "map.json", "output": "o.npz", "stabilise": False,
                           "neutral-frames": "0:10", "method": "ltsa", "dim": 3, "batch_size": 100})
    assert job.inputs == TakeInputs(Path("m.obj"), Path("t.c3d"), Path("map.json"))
    assert job.preparation.stabilise is False and job.preparation.neutral_frames == "0:10"
    assert job.driver.method == "sslpa-ltsa" and job.driver.params == {"dim": 3} and job.driver.batch_size == 100
    with pytest.raises(fd.FaceDriveError, match="row 3: unknown option 'beta'"):  # rbf has no beta
        job_from_fields({"mesh": "m", "take": "t", "map": "p", "output": "o.npz", "method": "rbf", "beta": 2},
                        where="row 3")


@pytest.mark.parametrize(("fields", "match"), [
    (dict(mesh_units="inch"), "mesh_units must be one of mm, cm, m"),
    (dict(max_gap_frames=2.0), "max_gap_frames must be an integer"),
    (dict(stabilise="yes"), "stabilise must be True or False"),
    (dict(repose_head=True, stabilise=False), "repose_head: needs stabilise=True"),
    (dict(anchors="everywhere"), "anchors: expected 'auto', 'none'"),
])
def test_each_preparation_field_is_checked_where_it_is_declared(fields, match):
    with pytest.raises(fd.FaceDriveError, match=match):
        TakePreparation(**fields)


@pytest.mark.parametrize(("fields", "match"), [
    (dict(output=Path("o.npz"), glb_targets=3), "--glb-targets: applies to GLB and FBX output only"),
    (dict(output=Path("o.csv")), "needs --rig"),
    (dict(output=Path("o.glb"), glb_targets=200), f"exceed --glb-max-targets {GLB_MAX_TARGETS}"),
    (dict(output=Path("o.abc")), "unknown output '.abc'"),
    (dict(output=Path("o.npz"), blender=Path("blender")), "--blender: applies to FBX output only"),
    (dict(output=Path("o.glb"), curves="livelink"), "--curves: applies to a rig's weights CSV"),
    (dict(output=Path("o.npz"), frame_format="obj"), "--frame-format: applies to a folder"),
])
def test_output_options_are_checked_against_the_writer_registry(fields, match):
    with pytest.raises(fd.FaceDriveError, match=match):
        OutputConfig(**fields)
