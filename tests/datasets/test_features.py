"""Manual, random and file-given feature vertex sets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from facedrive.datasets import (
    MANUAL_COUNTS,
    RESOLUTIONS,
    load_feature_file,
    manual_features,
    manual_plus_random,
    manual_points,
    map_points_to_mesh,
    random_features,
)
from facedrive.datasets import features as feat
from facedrive.errors import FaceDriveError
from facedrive.mesh import triangulate

SIZES = (30, 60, 120, 201)


def test_data_file_is_what_the_procedure_derives():
    # ict_manual.json must be reproducible from the model by the documented procedure
    derived = feat.derive_manual_points()
    stored = feat._manual_data()
    for key in ("points", "region", "landmark", "sets", "defaults"):
        assert stored[key] == json.loads(json.dumps(derived[key])), key


@pytest.mark.parametrize("size", SIZES)
def test_manual_sets_have_the_right_size_unique_and_in_range(size, full_model):
    idx, names = manual_points(size)
    assert idx.dtype == np.int64 and idx.shape == (size,) and len(names) == size
    assert len(set(idx.tolist())) == size and len(set(names)) == size
    assert idx.min() >= 0 and idx.max() < full_model.n_vertices


def test_sets_are_nested_and_defaults_follow_the_paper():
    names = [manual_points(size)[1] for size in SIZES]
    for small, large in zip(names, names[1:], strict=False):
        assert large[: len(small)] == small
    assert MANUAL_COUNTS == {"sparse": 30, "mediate": 60, "dense": 120, "full": 201}
    assert len(manual_points()[0]) == 201


def test_landmarks_are_named_in_ibug_order(full_model):
    data = feat._manual_data()
    assert len(data["landmark"]) == 68
    for name, number in data["landmark"].items():
        assert data["points"][name] == full_model.landmarks[number]
    assert data["landmark"]["jaw_08"] == 8 and data["landmark"]["eye_r_0"] == 36
    assert data["landmark"]["lip_inner_0"] == 60


@pytest.mark.parametrize("size", SIZES)
def test_sets_are_mirror_symmetric(size, full_model):
    idx, _ = manual_points(size)
    pos = full_model.neutral[idx]
    mirrored = pos * np.array([-1.0, 1.0, 1.0])
    gap = np.linalg.norm(mirrored[:, None] - pos[None], axis=2).min(axis=1)
    assert gap.max() < 0.02  # the ICT neutral is symmetric to 0.005 cm


def test_points_sit_on_their_parts(full_model):
    import igl

    v = full_model.neutral
    data = feat._manual_data()
    pos = {n: v[i] for n, i in data["points"].items()}
    lm = v[full_model.landmarks]
    loops = [np.array(loop) for loop in igl.boundary_loop_all(triangulate(full_model.faces))]
    eye_holes = [loop for loop in loops if len(loop) < 60]  # the two 42-vertex eye openings
    eye_rim = np.concatenate(eye_holes)
    for name, region in data["region"].items():
        p = pos[name]
        if region.startswith("eye"):
            assert np.linalg.norm(v[eye_rim] - p, axis=1).min() < 0.5, name  # on the lid margin
            assert (p[0] < 0) == region.endswith("_r"), name
        elif region.startswith("brow"):
            assert p[1] > lm[36:48, 1].max(), name  # above the eyes
        elif region == "lip_inner" or region == "lip_outer":
            assert lm[33, 1] > p[1] > lm[8, 1] and abs(p[0]) <= abs(lm[48, 0]) + 0.3, name
        elif region.startswith("chin"):
            assert p[1] < lm[57, 1] and abs(p[0]) < abs(lm[6, 0]), name
        elif region.startswith("cheek"):
            assert lm[8, 1] < p[1] < lm[[40, 41, 46, 47], 1].min() and abs(p[0]) > abs(lm[31, 0]), name
            assert (p[0] < 0) == region.endswith("_r"), name
        elif region.startswith("forehead"):
            assert p[1] > lm[17:27, 1].max(), name
    # contour midpoints lie between their two landmarks along the contour
    a, b = pos["lip_inner_1"], pos["lip_inner_2"]
    m = pos["lip_inner_1.5"]
    assert np.linalg.norm(m - (a + b) / 2) < 0.3


def test_fill_points_keep_clear_of_each_other_and_the_contours(full_model):
    data = feat._manual_data()
    v = full_model.neutral
    names = list(data["points"])
    fill = [n for n in names if data["region"][n].split("_")[0] in ("cheek", "chin", "forehead")]
    others = [n for n in names if n not in fill]
    pf = v[[data["points"][n] for n in fill]]
    po = v[[data["points"][n] for n in others]]
    assert np.linalg.norm(pf[:, None] - po[None], axis=2).min() > 0.4
    d = np.linalg.norm(pf[:, None] - pf[None], axis=2)
    np.fill_diagonal(d, np.inf)
    assert d.min() > 0.4


@pytest.mark.parametrize("name", ["sparse", "mediate", "dense"])
def test_manual_features_on_each_resolution(decimations, full_model, name):
    model = decimations[name].model
    idx, names = manual_features(name, model=model)
    size = MANUAL_COUNTS[name]
    assert idx.dtype == np.int64 and idx.shape == (size,) and names == manual_points(size)[1]
    assert len(set(idx.tolist())) == size and idx.min() >= 0 and idx.max() < RESOLUTIONS[name]
    again, _ = manual_features(name, model=model)
    np.testing.assert_array_equal(idx, again)
    # landmarks are kept by the decimation, so they map exactly
    full_idx, _ = manual_points(size)
    dist = np.linalg.norm(model.neutral[idx] - full_model.neutral[full_idx], axis=1)
    is_landmark = np.array([n in feat._manual_data()["landmark"] for n in names])
    assert np.all(dist[is_landmark] == 0)
    assert dist.mean() < 0.1


def test_manual_features_loads_the_resolution_from_the_cache(decimations, resolution_cache):
    idx, _ = manual_features("sparse", 60, cache_dir=resolution_cache)
    np.testing.assert_array_equal(idx, manual_features("sparse", 60, model=decimations["sparse"].model)[0])


def test_manual_features_on_the_full_skin():
    idx, names = manual_features("full")
    np.testing.assert_array_equal(idx, manual_points(201)[0])
    idx120, names120 = manual_features("full", 120)
    assert names120 == names[:120]


def test_manual_features_rejects_bad_arguments():
    with pytest.raises(FaceDriveError, match="resolution must be one of"):
        manual_features("coarse")
    with pytest.raises(FaceDriveError, match="count \\(points of a manual set\\) must be one of .*got '45'"):
        manual_features("full", 45)
    with pytest.raises(FaceDriveError, match="count must be an integer"):
        manual_points(True)


def test_map_points_to_mesh_takes_the_next_nearest_free_vertex():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [3, 0, 0], [10, 0, 0]])
    p = np.array([[0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0], [0.0, 0, 0]])
    # all four want vertex 0; in order they get 0, then 1, 2, 3 (next nearest free)
    assert map_points_to_mesh(p, v).tolist() == [0, 1, 2, 3]
    with pytest.raises(FaceDriveError, match="cannot place 5"):
        map_points_to_mesh(np.zeros((5, 3)), v)


def test_map_points_to_mesh_beyond_the_sixteen_nearest():
    v = np.stack([np.arange(40.0), np.zeros(40), np.zeros(40)], axis=1)
    p = np.zeros((20, 3))
    out = map_points_to_mesh(p, v)
    assert out.tolist() == list(range(20))


def test_random_features_are_seeded_distinct_and_nested():
    a = random_features(500, 50, seed=4)
    assert a.dtype == np.int64 and len(set(a.tolist())) == 50 and a.min() >= 0 and a.max() < 500
    np.testing.assert_array_equal(a, random_features(500, 50, seed=4))
    assert not np.array_equal(a, random_features(500, 50, seed=5))
    np.testing.assert_array_equal(random_features(500, 20, seed=4), a[:20])
    excl = np.arange(0, 500, 2)
    b = random_features(500, 250, seed=1, exclude=excl)
    assert set(b.tolist()) == set(range(1, 500, 2))


def test_random_features_rejects_bad_arguments():
    with pytest.raises(FaceDriveError, match="cannot draw 11"):
        random_features(10, 11, seed=0)
    with pytest.raises(FaceDriveError, match="cannot draw 6"):
        random_features(10, 6, seed=0, exclude=[0, 1, 2, 3, 4])
    with pytest.raises(FaceDriveError, match="count"):
        random_features(10, 2.5, seed=0)
    with pytest.raises(FaceDriveError, match="exclude"):
        random_features(10, 2, seed=0, exclude=[10])


def test_manual_plus_random_matches_the_paper_counts(decimations):
    for name, extra in (("sparse", 50), ("mediate", 150), ("dense", 200)):
        model = decimations[name].model
        idx, names = manual_plus_random(name, extra, seed=7, model=model)
        manual, _ = manual_features(name, model=model)
        assert len(idx) == MANUAL_COUNTS[name] + extra == len(names)
        assert len(set(idx.tolist())) == len(idx) and idx.max() < model.n_vertices
        np.testing.assert_array_equal(idx[: len(manual)], manual)
        assert names[-1] == f"random_{extra - 1:03d}"
        np.testing.assert_array_equal(idx, manual_plus_random(name, extra, seed=7, model=model)[0])
    full_idx, _ = manual_plus_random("full", 200, seed=0, count=120)
    assert len(set(full_idx.tolist())) == 320


# ----------------------------------------------------------------------------- feature files


def test_load_text_one_per_line_and_csv(tmp_path):
    p = tmp_path / "m.txt"
    p.write_text("# markers\n5\n 2 \n\n9  # chin\n")
    idx, names = load_feature_file(p, 10)
    assert idx.tolist() == [5, 2, 9] and names is None and idx.dtype == np.int64
    c = tmp_path / "m.csv"
    c.write_text("1,4, 7\n8\n")
    assert load_feature_file(c, 10)[0].tolist() == [1, 4, 7, 8]


def test_load_json_list_and_object(tmp_path):
    p = tmp_path / "m.json"
    p.write_text("[3, 0, 6]")
    assert load_feature_file(p, 7)[0].tolist() == [3, 0, 6]
    q = tmp_path / "named.json"
    q.write_text(json.dumps({"chin": 4, "nose_tip": 1}))
    idx, names = load_feature_file(q, 7)
    assert idx.tolist() == [4, 1] and names == ["chin", "nose_tip"]
    # JSON content is recognised without the suffix
    r = tmp_path / "named.markers"
    r.write_text('{"a": 2}')
    assert load_feature_file(r, 7)[1] == ["a"]


def test_the_manual_data_file_round_trips_through_the_loader(tmp_path):
    idx, names = manual_points(120)
    p = tmp_path / "set.json"
    p.write_text(json.dumps(dict(zip(names, idx.tolist(), strict=True))))
    got, got_names = load_feature_file(p, 11248)
    np.testing.assert_array_equal(got, idx)
    assert got_names == names


@pytest.mark.parametrize(
    "filename, content, message",
    [
        ("m.txt", "1\n2\nabc\n", "index 'abc' is not an integer"),
        ("m.txt", "1, 2.5", "index '2.5' is not an integer"),
        ("m.txt", "1\n12\n3\n", "index 12 is out of range 0..9"),
        ("m.txt", "1\n-1\n", "index -1 is negative"),
        ("m.txt", "4\n2\n4\n", "index 4 is repeated"),
        ("m.txt", "\n# nothing\n  \n", "no feature vertex indices"),
        ("m.txt", "", "no feature vertex indices"),
        ("m.json", "[1, 2,", "not valid JSON"),
        ("m.json", "[1, 2.0]", "entry 1: index 2.0 is not an integer"),
        ("m.json", "[1, true]", "is not an integer"),
        ("m.json", '{"chin": "4"}', "chin: index '4' is not an integer"),
        ("m.json", "[]", "no feature vertex indices"),
        ("m.json", "7", "expected a JSON list"),
        ("m.json", '{"a": 3, "b": 3}', "index 3 is repeated"),
        ("m.json", "[0, 10]", "index 10 is out of range"),
        ("m.json", "[0, 99999999999999999999999]", "index 99999999999999999999999 is out of range"),
        ("m.json", '{"a": 1, "a": 2}', "name 'a' is repeated"),
    ],
)
def test_feature_file_errors_name_the_file_and_the_problem(tmp_path, filename, content, message):
    p = tmp_path / filename
    p.write_text(content)
    with pytest.raises(FaceDriveError, match=message) as err:
        load_feature_file(p, 10)
    assert str(p) in str(err.value) and "\n" not in str(err.value)


def test_feature_file_missing_or_not_a_file(tmp_path):
    with pytest.raises(FaceDriveError, match="no such file"):
        load_feature_file(tmp_path / "absent.txt", 10)
    with pytest.raises(FaceDriveError, match="not a file"):
        load_feature_file(tmp_path, 10)
    b = tmp_path / "bin.txt"
    b.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(FaceDriveError, match="cannot read"):
        load_feature_file(b, 10)
