"""Automatic stable markers, neutral frames and regions."""

from __future__ import annotations

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.motion import Take
from facedrive.motion.auto import (DEFAULT_NEUTRAL_POLICY, NEUTRAL_POLICIES, choose_neutral_frames, held_pose,
                                   choose_stable_markers, marker_regions)


def _take(seed=0):
    rng = np.random.default_rng(seed)
    head = rng.normal(size=(6, 3)) * 50
    frames = np.repeat(head[None], 60, axis=0) + rng.normal(size=(60, 6, 3)) * 0.01
    moving = head[:2] + rng.normal(size=(60, 2, 3)) * 4
    names = ["forehead_l", "a", "b", "c", "d", "e", "jaw", "x"]
    return Take(np.concatenate([frames, moving], axis=1), names, 30.0)


def test_stable_markers_are_the_rigid_ones_never_jaw():
    choice = choose_stable_markers(_take(), count=6)
    assert sorted(choice.names) == ["a", "b", "c", "d", "e", "forehead_l"]
    assert choice.residual < 0.1
    with pytest.raises(FaceDriveError, match="at least 4"):
        choose_stable_markers(_take().select(markers=["a", "b", "jaw", "x"]))


def test_neutral_frames_find_the_rest_window():
    rest = np.zeros((1, 4, 3))
    take = np.concatenate([rest + 3.0] * 30 + [rest] * 60 + [rest - 3.0] * 20 + [rest] * 30)
    choice = choose_neutral_frames(take, frame_rate=60.0)
    assert choice.distance == pytest.approx(0.0) and choice.frames.stop - choice.frames.start == 15
    assert 30 <= choice.frames.start < 90 or choice.frames.start >= 110
    with pytest.raises(FaceDriveError, match="no frame"):
        choose_neutral_frames(np.full((5, 4, 3), np.nan), frame_rate=30.0)


def test_regions_cover_every_marker_once():
    rng = np.random.default_rng(0)
    neutral = rng.normal(size=(20, 3))
    names = [f"m{i}" for i in range(20)]
    regions = marker_regions(neutral, names, n_regions=4)
    members = sorted(n for r in regions.values() for n in r)
    assert members == sorted(names) and all(len(r) >= 2 for r in regions.values())
    with pytest.raises(FaceDriveError, match="n_regions"):
        marker_regions(neutral[:5], names[:5], n_regions=4)


def _expressive(place="middle", fraction=0.15, seed=0):
    """A 6 s expressive ICT take (actor identity 3, mesh identity 2) and the mesh's marker points."""
    from facedrive.datasets import load_face_model
    from facedrive.motion import resolve_marker_map, stabilise, synthesize_take

    model = load_face_model()
    synthetic = synthesize_take(seed=seed, duration_s=6.0, performance="expressive", neutral_fraction=fraction,
                                neutral_at=place, noise_mm=0.1, dropout_rate=0.05, actor_identity_seed=3)
    mesh = model.mesh(synthetic.target_neutral(model))
    columns, binding = resolve_marker_map(synthetic.take, synthetic.marker_map, mesh)
    positions = stabilise(synthetic.take.to_units("cm")).positions[:, columns]
    return synthetic, positions, binding.points(mesh.vertices)


@pytest.mark.parametrize("place", ["start", "middle", "end"])
def test_the_default_neutral_is_the_rest_hold_of_an_expressive_take(place):
    synthetic, positions, mesh_points = _expressive(place)
    hold = synthetic.neutral_frames
    choice = choose_neutral_frames(positions, 30.0, mesh_points=mesh_points)
    assert choice.policy == DEFAULT_NEUTRAL_POLICY and set(choice.candidates) == set(NEUTRAL_POLICIES)
    # the hold, grown from the window to most of it; the first frames of a 0.3 s fade are within the noise
    chosen = choice.frames
    assert synthetic.expression_weights[chosen].max() < 0.15, (chosen, hold)
    assert chosen.stop - chosen.start >= 0.8 * (hold.stop - hold.start), (chosen, hold)
    assert 0.0 <= choice.confidence <= 1.0
    if choice.disagreeing:
        assert "disagree" in choice.warning and "--neutral-frames" in choice.warning
    else:
        assert choice.warning is None


def test_the_median_pose_is_an_expression_when_the_face_rarely_rests():
    rng = np.random.default_rng(0)
    rest = rng.normal(size=(20, 3)) * 3.0
    smile = rest + rng.normal(size=(20, 3)) * 0.5
    take = np.concatenate([np.repeat(rest[None], 15, 0), np.repeat(smile[None], 85, 0)])
    take += rng.normal(size=take.shape) * 0.01
    # the mesh: another face (0.1 of identity difference), larger, turned and moved
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    mesh_points = 1.2 * (rest + rng.normal(size=rest.shape) * 0.1) @ turn.T + 5.0
    choice = choose_neutral_frames(take, frame_rate=20.0, mesh_points=mesh_points)
    assert choice.frames.stop <= 15 and choice.candidates["median"].start >= 15
    assert "median" in choice.disagreeing and "median" in choice.warning
    assert choice.confidence > 0.5
    median = choose_neutral_frames(take, frame_rate=20.0, mesh_points=mesh_points, policy="median")
    assert median.frames.start >= 15 and "by median," in str(median)


def test_without_mesh_points_the_mesh_terms_are_left_out():
    _, positions, _ = _expressive("start")
    choice = choose_neutral_frames(positions, 30.0)
    assert choice.policy == "density" and not any("mesh" in c or "shape" in c for c in choice.candidates)
    assert choose_neutral_frames(positions, 30.0, policy="shape+median").policy == "median"
    assert choose_neutral_frames(positions, 30.0, policy="mesh").policy == "density"


def test_neutral_choice_refuses_bad_arguments():
    _, positions, mesh_points = _expressive("start")
    with pytest.raises(FaceDriveError, match="policy"):
        choose_neutral_frames(positions, 30.0, policy="mode")
    with pytest.raises(FaceDriveError, match="policy"):
        choose_neutral_frames(positions, 30.0, policy="mesh+mesh")
    with pytest.raises(FaceDriveError, match="mesh_points"):
        choose_neutral_frames(positions, 30.0, mesh_points=mesh_points[:-1])


def test_a_window_need_not_see_every_marker():
    rest = np.zeros((1, 10, 3)) + np.arange(10)[None, :, None]
    take = np.concatenate([rest] * 40)
    take[:30, 3] = np.nan  # marker 3 is missing from the rest hold 0..29
    take[30:] += 0.5
    choice = choose_neutral_frames(take, frame_rate=40.0, policy="median")
    assert choice.frames.stop <= 30  # the rest hold, not the other pose that sees marker 3
    pose, apart = held_pose(take, choice.frames)  # marker 3 from the nearest pose that sees it, and said so
    assert pose[3] == pytest.approx(rest[0, 3] + 0.5) and apart[3] > 0 and (np.delete(apart, 3) == 0).all()
    take = take[:, :4].copy()
    take[:, 3] = np.nan
    take[::2, 3] = 0.0  # every other frame lacks a quarter of the markers: no window is whole
    with pytest.raises(FaceDriveError, match="80 %"):
        choose_neutral_frames(take, frame_rate=40.0)


def test_the_shape_score_sees_a_local_expression_through_a_smooth_identity_difference():
    rng = np.random.default_rng(1)
    # 60 markers on a face-like cap; the actor: an affine map of the mesh's layout plus a smooth warp larger
    # than the expression, which moves 6 neighbouring markers (a local bulge) and is held for 85 % of the take
    angles = rng.uniform([-1.0, -1.0], [1.0, 1.0], size=(60, 2))
    mesh_points = np.column_stack([np.sin(angles[:, 0]), np.sin(angles[:, 1]), np.cos(angles).prod(axis=1)]) * 8.0
    affine = np.array([[1.1, 0.1, 0.0], [-0.05, 0.95, 0.1], [0.0, 0.05, 1.0]])
    rest = mesh_points @ affine.T + 3.0 + 0.6 * np.sin(mesh_points[:, [1, 2, 0]] / 8.0 * np.pi)
    bulge = np.argsort(np.linalg.norm(mesh_points - mesh_points[0], axis=1))[:6]
    expression = rest.copy()
    expression[bulge] += [0.0, 0.0, 0.4]
    take = np.concatenate([np.repeat(rest[None], 15, 0), np.repeat(expression[None], 85, 0)])
    take += rng.normal(size=take.shape) * 0.01
    shape = choose_neutral_frames(take, frame_rate=20.0, mesh_points=mesh_points)
    assert shape.policy == "shape" and shape.frames.stop <= 15, shape
    assert shape.candidates["median"].start >= 15 and "median" in shape.disagreeing
    assert choose_neutral_frames(take, frame_rate=20.0, mesh_points=mesh_points, policy="median").frames.start >= 15


def test_a_window_may_miss_a_marker_that_the_same_pose_elsewhere_sees():
    rest = np.zeros((1, 5, 3)) + np.arange(5)[None, :, None]
    take = np.concatenate([rest] * 20 + [rest + 0.5] * 30 + [rest] * 30)  # rest at 0..19 and 50..79
    take += np.random.default_rng(0).normal(size=take.shape) * 0.001
    take[:20, 4] = np.nan  # marker 4 missing over the first rest hold only
    choice = choose_neutral_frames(take, frame_rate=40.0, policy="median")
    assert choice.frames.stop <= 20 or choice.frames.start >= 50
    pose, apart = held_pose(take, slice(0, 20))
    np.testing.assert_allclose(pose, rest[0], atol=0.01)  # marker 4 from frames 50..79, not the 0.5 pose
    assert apart[4] < 0.01 and (apart[:4] == 0).all()
    pose, apart = held_pose(take[:50], slice(0, 20))  # seen only in the other pose: from there, and said so
    np.testing.assert_allclose(pose[4], rest[0, 4] + 0.5, atol=0.01)
    assert apart[4] == pytest.approx(0.5 * np.sqrt(3 * 4 / 4), rel=0.05)
    take[:, 4] = np.nan
    assert np.isnan(held_pose(take, slice(0, 20))[0][4]).all()
