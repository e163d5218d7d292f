"""Driver settings chosen by the take itself (issue 18): leave-one-out over a sample of its frames."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.animate import DriverConfig, TakePreparation, build_take_driver, prepare_take
from facedrive.drivers import SSLPA_PARAMETERS
from facedrive.errors import FaceDriveError
from facedrive.loo import LeaveOneOut
from facedrive.motion import Take
from facedrive.tune import MIN_GAIN, tune_prepared

from tests.helpers import quad_grid

N_MARKERS, N_FRAMES = 30, 40


@pytest.fixture(scope="module")
def prepared():
    """A curved grid whose 30 markers follow a smooth non-affine motion with 0.02 mm of noise."""
    grid = quad_grid(12, 12)
    rng = np.random.default_rng(0)
    markers = rng.choice(grid.n_vertices, N_MARKERS, replace=False)
    v = grid.vertices
    field = np.stack([0.05 * np.sin(3 * v[:, 1]), 0.05 * np.cos(2 * v[:, 0]), 0.1 * v[:, 0] * v[:, 1]], axis=1)
    phase = np.sin(2 * np.pi * np.linspace(0, 1, N_FRAMES))[:, None, None]
    positions = v[markers] + phase * field[markers] + 0.002 * rng.standard_normal((N_FRAMES, N_MARKERS, 3))
    names = [f"m{i}" for i in range(N_MARKERS)]
    take = Take(positions * 10.0, names, 30.0, units="mm")
    return prepare_take(grid, take, dict(zip(names, map(int, markers), strict=True)),
                        TakePreparation(stabilise=False, retarget=None, neutral_frames="0:5", anchors="none",
                                        align=False, mesh_units="cm"))


def loo_rms(prepared, params, frames):
    driver = build_take_driver(DriverConfig(params={**params, "dtype": "float64"}), prepared)
    positions = prepared.positions[frames]
    return float(np.sqrt(np.nanmean(np.linalg.norm(positions - LeaveOneOut(driver).predict(positions), axis=2) ** 2)))


def test_tuning_is_never_worse_than_its_start_and_its_scores_are_the_leave_one_out_rms(prepared):
    tuned = tune_prepared(prepared, DriverConfig(), frames=20, seed=3)
    assert tuned.trials[0]["name"] == "defaults" and len(tuned.frames) == 20
    assert tuned.tuned_loo <= tuned.default_loo
    # the scores are what leave-one-out gives for those settings on those frames, recomputed here
    assert tuned.default_loo == pytest.approx(loo_rms(prepared, {}, tuned.frames), rel=1e-9)
    assert tuned.tuned_loo == pytest.approx(loo_rms(prepared, tuned.params, tuned.frames), rel=1e-9)
    # every setting tried came from the registry's parameters; none beat the choice by more than MIN_GAIN
    assert {t["name"] for t in tuned.trials[1:]} <= {p.name for p in SSLPA_PARAMETERS} | {"anchors"}
    assert min(t["loo"] for t in tuned.trials) >= tuned.tuned_loo * (1 - MIN_GAIN)
    assert "leave-one-out RMS" in tuned.summary() and " cm " in tuned.summary()
    assert tuned.anchor_radius is None and "anchors" not in {t["name"] for t in tuned.trials}  # given: not tuned
    # seeded: the same sample again
    np.testing.assert_array_equal(tune_prepared(prepared, DriverConfig(), frames=20, seed=3).frames, tuned.frames)


def test_a_poor_start_is_moved_to_a_better_setting_and_the_change_is_reported(prepared):
    tuned = tune_prepared(prepared, DriverConfig(params={"dim": 1, "beta": 0.5}), frames=20)
    assert tuned.changed["dim"][0] == 1 and tuned.params["dim"] != 1  # a curved motion is not one-dimensional
    assert tuned.gain > 0.2 and tuned.tuned_loo < tuned.default_loo * (1 - MIN_GAIN)
    assert tuned.params["dim"] == tuned.changed["dim"][1]


def test_a_prior_is_kept_and_not_tuned(prepared):
    training = np.zeros((3, prepared.mesh.n_vertices, 3))
    tuned = tune_prepared(prepared, DriverConfig(params={"prior": training}), frames=10)
    assert tuned.params["prior"] is training and "prior" not in tuned.changed


def test_tuning_needs_an_sslpa_driver(prepared):
    with pytest.raises(FaceDriveError, match="method: tuning scores settings by leave-one-out.*not rbf"):
        tune_prepared(prepared, DriverConfig("rbf"))


def test_tune_driver_is_the_library_call(tmp_path):
    assert fd.tune_driver is fd.tune.tune_driver


def test_animate_tune_refuses_a_baseline_with_one_line(tmp_path, capsys):
    from facedrive.cli import main
    from facedrive.sampledata import write_sample_data

    sample = write_sample_data(tmp_path / "sample")
    code = main(["animate", str(sample["neutral.obj"]), str(sample["take.c3d"]), "--map",
                 str(sample["marker-map.json"]), "--method", "rbf", "--tune", "-o", str(tmp_path / "out.npz")])
    err = capsys.readouterr().err
    assert code == 2 and "--tune: chooses an SSLPA driver's settings" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out.npz").exists()


def test_animate_tune_drives_with_the_chosen_settings_and_says_the_gain(prepared, tmp_path, capsys):
    import json

    from facedrive.cli import main
    from facedrive.mesh import save_mesh
    from facedrive.motion import write_take

    save_mesh(tmp_path / "grid.obj", prepared.mesh)
    names = list(prepared.binding.names)
    write_take(tmp_path / "take.npz", Take(prepared.positions * 10.0, names, 30.0, units="mm"))
    (tmp_path / "map.json").write_text(json.dumps(dict(zip(names, map(int, prepared.binding.vertices), strict=True))))
    common = ["animate", str(tmp_path / "grid.obj"), str(tmp_path / "take.npz"), "--map", str(tmp_path / "map.json"),
              "--no-stabilise", "--scaling", "off", "--no-align", "--neutral-frames", "0:5", "--anchors", "none",
              "--quiet"]
    assert main([*common, "--dim", "1", "--tune", "-o", str(tmp_path / "tuned.npz")]) == 0
    said = capsys.readouterr().err
    assert "tuning: leave-one-out RMS" in said and "dim 1 -> " in said and "x the set-up" in said
    # the drive used what tuning the same take (every frame: fewer than the sample) chooses
    chosen = tune_prepared(prepared, DriverConfig(params={"dim": 1})).params
    flags = [x for name, value in chosen.items() for x in (f"--{name}", str(value))]
    assert main([*common, *flags, "-o", str(tmp_path / "fixed.npz")]) == 0
    tuned, fixed = np.load(tmp_path / "tuned.npz"), np.load(tmp_path / "fixed.npz")
    key = next(k for k in tuned.files if tuned[k].ndim == 3)
    np.testing.assert_allclose(tuned[key], fixed[key], atol=1e-5)


def test_automatic_anchors_have_their_radius_tuned(prepared):
    import dataclasses
    import inspect

    from facedrive.anchors import auto_anchors

    automatic = dataclasses.replace(prepared, preparation=dataclasses.replace(prepared.preparation, anchors="auto"))
    tuned = tune_prepared(automatic, DriverConfig(), frames=10)
    default = inspect.signature(auto_anchors).parameters["radius_factor"].default
    tried = [t["anchors"] for t in tuned.trials if t["name"] == "anchors"]
    assert "none" in tried and len(tried) == 3 and default not in tried  # the default is the starting point
    assert tuned.anchor_radius in (*tried, default)
    if tuned.anchor_radius == "none":
        assert len(tuned.anchors) == 0 and "anchors" in tuned.changed
