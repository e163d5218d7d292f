"""Every command's parsed defaults are the library's: one default driver, one set of driver and take defaults."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from facedrive import FaceDriver
from facedrive.solve import Formulation, PatchModel, SolveOptions
from facedrive.animate import DriverConfig, TakePreparation, animate_take
from facedrive.cli import _preparation, animate_job, build_parser
from facedrive.drivers import DEFAULT_DRIVER, SSLPA_PARAMETERS, driver_names, make_driver
from facedrive.evaluate import leave_one_out
from facedrive.export.gltf import GLB_MAX_TARGETS
from facedrive.pipeline import OutputConfig, job_from_fields
from facedrive.planning import plan_markers

REQUIRED = {
    "drive": ["drive", "s.obj", "--markers", "m.txt", "--positions", "p.csv", "-o", "o.obj"],
    "animate": ["animate", "m.obj", "t.c3d", "--map", "map.json", "-o", "o.glb"],
    "evaluate": ["evaluate", "m.obj", "t.c3d", "--map", "map.json"],
    "plan-markers": ["plan-markers", "m.obj", "--count", "10", "-o", "l.json"],
    "view": ["view", "a.glb"],
    "batch": ["batch", "m.json", "-o", "out"],
}


def _defaults(function) -> dict:
    return {k: p.default for k, p in inspect.signature(function).parameters.items()
            if p.default is not inspect.Parameter.empty}


def _preparation_fields(preparation: TakePreparation) -> dict:
    return {f.name: getattr(preparation, f.name) for f in dataclasses.fields(preparation)}


def test_the_library_has_one_default_driver():
    assert driver_names()[0] == DEFAULT_DRIVER == "sslpa-ltsa"
    assert _defaults(animate_take)["method"] == DEFAULT_DRIVER
    assert _defaults(leave_one_out)["method"] == DEFAULT_DRIVER
    assert _defaults(plan_markers)["driver"] == DEFAULT_DRIVER
    assert DriverConfig().method == DEFAULT_DRIVER
    assert PatchModel().method == DEFAULT_DRIVER.removeprefix("sslpa-")
    driver = make_driver(DEFAULT_DRIVER, *_tiny())
    assert isinstance(driver, FaceDriver) and driver.method == PatchModel().method
    built = {"dim": driver.dim, "beta": driver.beta, "patches": driver.patches.kind, "k": PatchModel().k,
             "formulation": driver.formulation, "solver": SolveOptions().solver,
             "unlabelled": Formulation().unlabelled}
    for param in SSLPA_PARAMETERS:
        assert built[param.name] == param.default, param.name


def _tiny():
    import numpy as np

    from facedrive import Mesh

    g = np.stack(np.meshgrid(np.arange(4.0), np.arange(4.0)), -1).reshape(-1, 2)
    vertices = np.c_[g, np.zeros(len(g))]
    faces = np.array([[i + 4 * j, i + 1 + 4 * j, i + 5 + 4 * j, i + 4 + 4 * j] for j in range(3) for i in range(3)])
    return Mesh(vertices, faces), np.array([0, 3, 5, 10, 12, 15])


@pytest.mark.parametrize("command", ["drive", "animate", "evaluate", "plan-markers"])
def test_every_driving_command_defaults_to_the_library_driver(command):
    args = build_parser().parse_args(REQUIRED[command])
    assert args.method == DEFAULT_DRIVER
    if command in ("drive", "animate"):
        for param in SSLPA_PARAMETERS:
            assert getattr(args, param.name) == param.default, param.name


@pytest.mark.parametrize("command", ["animate", "evaluate", "view"])
def test_every_preparing_command_defaults_to_the_library_preparation(command):
    args = build_parser().parse_args(REQUIRED[command])
    assert _preparation_fields(_preparation(args)) == _preparation_fields(TakePreparation())


def test_animate_and_batch_map_to_the_same_default_job():
    job = animate_job(build_parser().parse_args(REQUIRED["animate"]))
    assert _preparation_fields(job.preparation) == _preparation_fields(TakePreparation())
    assert job.driver.method == DEFAULT_DRIVER and job.output.glb_max_targets == GLB_MAX_TARGETS
    assert OutputConfig.glb_max_targets == GLB_MAX_TARGETS
    assert job.driver.params == {p.name: p.default for p in SSLPA_PARAMETERS}
    row = job_from_fields({"mesh": "m.obj", "take": "t.c3d", "map": "map.json", "output": "o.glb"})
    assert _preparation_fields(row.preparation) == _preparation_fields(TakePreparation())
    assert row.driver.method == DEFAULT_DRIVER and row.output.glb_max_targets == GLB_MAX_TARGETS


def test_other_defaults_match_the_library():
    from facedrive.batch import DEFAULT_WORKERS

    assert build_parser().parse_args(REQUIRED["batch"]).workers == DEFAULT_WORKERS
    assert build_parser().parse_args(REQUIRED["evaluate"]).frame_step == _defaults(leave_one_out)["frame_step"]
    assert build_parser().parse_args(REQUIRED["drive"]).anchors == TakePreparation.anchors


@pytest.mark.parametrize("command", ["drive", "animate", "evaluate", "plan-markers"])
def test_help_says_the_default_driver(command, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args([command, "--help"])
    assert f"(default: {DEFAULT_DRIVER})" in " ".join(capsys.readouterr().out.split())


def test_old_option_spellings_still_work():
    parser = build_parser()
    assert parser.parse_args([*REQUIRED["evaluate"], "--methods", "rbf"]).method == "rbf"
    assert parser.parse_args([*REQUIRED["plan-markers"], "--driver", "biharmonic"]).method == "biharmonic"
    assert parser.parse_args([*REQUIRED["drive"], "--method", "lle"]).method == "sslpa-lle"
