"""Synthetic takes with ground truth, the default marker set and the bundled take."""

from __future__ import annotations

import numpy as np
import pytest

from facedrive.datasets import load_face_model
from facedrive.errors import FaceDriveError
from facedrive.motion import (
    DEFAULT_STABLE_MARKERS,
    Retargeter,
    default_marker_set,
    gap_report,
    load_bundled_take,
    neutral_pose,
    stabilise,
    synthesize_take,
)
from facedrive.motion.synthetic import bundled_take_paths


@pytest.fixture(scope="module")
def model():
    return load_face_model()


def test_default_marker_set(model):
    markers = default_marker_set(model, 100)
    assert len(markers.names) == len(set(markers.names)) == 100
    assert len(np.unique(markers.vertices)) == 100
    assert markers.vertices.max() < 9409  # on the face area
    np.testing.assert_array_equal(markers.vertices[:68], model.landmarks)
    assert markers.names[3] == "lm_jaw_03" and set(DEFAULT_STABLE_MARKERS) <= set(markers.names)
    assert sorted(markers.regions) == ["brows", "cheeks", "eyes", "head", "jaw", "mouth", "nose"]
    assert sorted(n for names in markers.regions.values() for n in names) == sorted(markers.names)
    # the stable markers barely move under any expression (< 2 mm at full weight)
    stable = markers.vertices[[markers.names.index(n) for n in markers.stable]]
    assert np.linalg.norm(model.expressions[:, stable], axis=2).max() < 0.2
    # left and right stable markers mirror each other
    left, right = (model.neutral[markers.vertices[markers.names.index(n)]] for n in ("temple_l", "temple_r"))
    np.testing.assert_allclose(left * [-1, 1, 1], right, atol=1e-4)
    dense = default_marker_set(model, 300)
    assert len(dense.names) == len(np.unique(dense.vertices)) == 300
    np.testing.assert_array_equal(dense.vertices[:80], markers.vertices[:80])
    with pytest.raises(FaceDriveError, match="n_markers"):
        default_marker_set(model, 50)


def test_synthetic_take_is_deterministic_for_a_seed(model):
    first = synthesize_take(seed=7, duration_s=3.0, model=model)
    again = synthesize_take(seed=7, duration_s=3.0, model=model)
    np.testing.assert_array_equal(first.take.positions, again.take.positions)
    np.testing.assert_array_equal(first.expression_weights, again.expression_weights)
    other = synthesize_take(seed=8, duration_s=3.0, model=model)
    assert not np.allclose(other.expression_weights, first.expression_weights)
    # each random part has its own stream: no noise leaves the motion as it was
    quiet = synthesize_take(seed=7, duration_s=3.0, noise_mm=0.0, model=model)
    np.testing.assert_array_equal(quiet.expression_weights, first.expression_weights)
    np.testing.assert_array_equal(quiet.head_rotations, first.head_rotations)


def test_synthetic_markers_are_the_actors_moved_vertices(model):
    synthetic = synthesize_take(seed=1, duration_s=2.0, fps=25.0, noise_mm=0.0, dropout_rate=0.0,
                                actor_scale=1.1, model=model)
    take = synthetic.take
    assert take.units == "mm" and take.frame_rate == 25.0 and take.n_frames == 50
    f = 40
    face = 1.1 * model.face(synthetic.actor_identity_weights, synthetic.expression_weights[f])
    expected = 10.0 * (face[synthetic.marker_set.vertices] @ synthetic.head_rotations[f].T) \
        + synthetic.head_translations[f]
    np.testing.assert_allclose(take.positions[f], expected, atol=1e-9)
    assert np.isfinite(take.positions).all()
    np.testing.assert_allclose(synthetic.actor_neutral, 10.0 * 1.1 * model.face(
        synthetic.actor_identity_weights)[synthetic.marker_set.vertices], atol=1e-9)


def test_expression_curves_and_head_motion_are_plausible(model):
    synthetic = synthesize_take(seed=0, duration_s=20.0, model=model)
    weights = synthetic.expression_weights
    names = model.expression_names
    assert weights.min() >= 0.0 and weights.max() <= 1.0
    assert np.abs(weights[synthetic.neutral_frames]).max() == 0.0  # the neutral hold
    jaw = weights[:, names.index("jawOpen")]
    assert jaw.max() > 0.4
    spectrum = np.abs(np.fft.rfft(jaw - jaw.mean()))
    freqs = np.fft.rfftfreq(len(jaw), 1 / 30.0)
    assert 2.0 < freqs[np.argmax(spectrum)] < 6.0  # syllable rate
    blink = weights[:, names.index("eyeBlink_L")] > 0.5
    onsets = np.flatnonzero(np.diff(blink.astype(int)) == 1)
    assert 2 <= len(onsets) <= 10 and blink.mean() < 0.1
    angles = np.degrees(np.arccos(np.clip((np.trace(synthetic.head_rotations, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert 2.0 < angles.max() < 18.0  # up to about 10 degrees about each axis


def test_dropouts_follow_the_rate(model):
    synthetic = synthesize_take(seed=2, duration_s=10.0, dropout_rate=0.05, model=model)
    fraction = np.isnan(synthetic.take.positions[..., 0]).mean()
    assert 0.02 < fraction < 0.08
    assert gap_report(synthetic.take, max_gap_frames=1).gaps


def test_ground_truth_is_the_target_with_the_takes_expressions(model):
    synthetic = synthesize_take(seed=3, duration_s=1.5, model=model)
    truth = synthetic.ground_truth(model, frames=slice(0, 45, 20))
    assert truth.shape == (3, model.n_vertices, 3)
    np.testing.assert_allclose(truth[0], model.face(synthetic.target_identity_weights), atol=1e-12)
    np.testing.assert_allclose(
        truth[2], model.face(synthetic.target_identity_weights, synthetic.expression_weights[40]), atol=1e-5)


def test_bundled_take_loads_and_reproduces_from_its_settings(model):
    paths = bundled_take_paths()
    assert sum(p.stat().st_size for p in paths.values()) < 2e6
    bundled = load_bundled_take()
    assert bundled.take.n_frames == 300 and bundled.take.n_markers == 100 and bundled.take.frame_rate == 30.0
    assert list(bundled.marker_map) == bundled.take.marker_names
    fresh = synthesize_take(**bundled.settings, model=model)
    np.testing.assert_array_equal(np.isnan(bundled.take.positions), np.isnan(fresh.take.positions))
    np.testing.assert_allclose(bundled.take.positions, fresh.take.positions, atol=1e-3, equal_nan=True)
    np.testing.assert_array_equal(bundled.expression_weights, fresh.expression_weights)
    np.testing.assert_array_equal(bundled.marker_set.vertices, fresh.marker_set.vertices)
    assert bundled.marker_set.regions == fresh.marker_set.regions


def test_stabilise_and_retarget_recover_the_target_feature_motion(model):
    """The motion pipeline on a clean take: feature positions within 0.3 mm of the ground truth."""
    synthetic = synthesize_take(seed=4, duration_s=4.0, noise_mm=0.0, dropout_rate=0.0, actor_scale=1.15,
                                model=model)
    vertices = synthetic.marker_set.vertices
    target = synthetic.target_neutral(model)
    truth = target[vertices] + np.tensordot(synthetic.expression_weights, model.expressions[:, vertices], 1)
    stabilised = stabilise(synthetic.take)
    neutral = neutral_pose(stabilised.take, synthetic.neutral_frames)
    retarget = Retargeter(neutral, target[vertices], scaling="global", align=True)
    features = retarget.apply(stabilised.positions)
    error = np.sqrt(((features - truth) ** 2).sum(-1).mean())
    motion = np.sqrt(((truth - target[vertices]) ** 2).sum(-1).mean())
    assert motion > 0.3  # cm: the take does move the face
    assert error < 0.05 * motion + 0.01
    # the head motion found is the one applied, relative to the reference (first) frame
    relative = synthetic.head_rotations @ synthetic.head_rotations[0].T
    assert np.abs(stabilised.rotations - relative).max() < 0.005


@pytest.mark.parametrize("place", ["start", "middle", "end"])
def test_an_expressive_take_rests_only_in_its_hold(place):
    from facedrive.motion import synthesize_take

    synthetic = synthesize_take(seed=4, duration_s=4.0, performance="expressive", neutral_fraction=0.25,
                                neutral_at=place)
    hold, weights = synthetic.neutral_frames, synthetic.expression_weights
    assert hold.stop - hold.start == 30 and (weights[hold] == 0).all()
    outside = np.setdiff1d(np.arange(len(weights)), np.arange(hold.start, hold.stop))
    assert (weights[outside].max(axis=1) > 0).all()  # never at rest outside the hold
    assert (weights[outside].max(axis=1) > 0.3).mean() > 0.6  # and mostly well away from it
    assert {"start": hold.start == 0, "middle": 0 < hold.start < hold.stop < 120, "end": hold.stop == 120}[place]
    with pytest.raises(FaceDriveError, match="neutral_at"):
        synthesize_take(duration_s=1.0, performance="expressive", neutral_at="late")
    with pytest.raises(FaceDriveError, match="performance"):
        synthesize_take(duration_s=1.0, performance="sing")


def test_a_blendshape_take_of_another_head_has_its_truth(face_model):
    from facedrive.motion.synthetic import blendshape_marker_vertices, synthesize_blendshape_take

    markers = blendshape_marker_vertices(face_model.neutral, face_model.expressions, count=40)
    held = {"purse": {"mouthPucker": 1.0}}
    synthetic = synthesize_blendshape_take(face_model.neutral, face_model.expressions, face_model.expression_names,
                                           markers, held, seed=1, duration_s=2.0, noise_mm=0.0, dropout_rate=0.0,
                                           head_motion=False, actor_warp_cm=0.0, neutral_at="middle")
    truth = synthetic.ground_truth()
    assert truth.shape == (60, face_model.n_vertices, 3)
    assert np.allclose(10.0 * truth[:, markers], synthetic.take.positions)  # the actor is the mesh here, in mm
    assert np.allclose(truth[synthetic.neutral_frames], face_model.neutral)
    with pytest.raises(FaceDriveError, match="no expression"):
        synthesize_blendshape_take(face_model.neutral, face_model.expressions, face_model.expression_names,
                                   markers, {"x": {"notAShape": 1.0}}, duration_s=1.0)
