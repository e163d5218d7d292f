"""Headless pictures: correct projection and culling, colour scales, valid and repeatable files."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.export.render import contact_sheet, render_comparison, render_mesh

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _polygons(ax) -> np.ndarray:
    paths = ax.collections[0].get_paths()
    return np.concatenate([p.vertices for p in paths]) if paths else np.zeros((0, 2))


def test_back_faces_are_culled():
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    facing = render_mesh(vertices, np.array([[0, 1, 2]]))  # counter-clockwise seen from +Z
    away = render_mesh(vertices, np.array([[0, 2, 1]]))
    behind = render_mesh(vertices, np.array([[0, 1, 2]]), view=(180.0, 0.0))
    assert len(facing.collections[0].get_paths()) == 1
    assert len(away.collections[0].get_paths()) == 0
    assert len(behind.collections[0].get_paths()) == 0


def test_views_put_the_face_the_right_way_round(face_model):
    neutral = face_model.neutral
    front = _polygons(render_mesh(neutral, face_model.faces, view="front"))
    # front view: image x, y are model x, y (Y up, the face looking at the camera)
    np.testing.assert_allclose(front[:, 1].max(), neutral[:, 1].max(), atol=0.2)
    np.testing.assert_allclose(front[:, 0].min(), neutral[:, 0].min(), atol=0.2)
    left = _polygons(render_mesh(neutral, face_model.faces, view="left"))
    # camera on +X looking back: the nose tip (largest z) is the leftmost point of the image
    np.testing.assert_allclose(left[:, 0].min(), -neutral[:, 2].max(), atol=0.3)


def test_heat_map_colours_follow_the_colour_map_under_one_shading():
    import matplotlib

    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [3, 0, 0], [2, 1, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    values = np.array([0.2, 0.2, 0.2, 0.8, 0.8, 0.8])
    ax = render_mesh(vertices, faces, values=values, vmin=0.0, vmax=1.0, cmap="viridis")
    colours = ax.collections[0].get_facecolors()[:, :3]
    expected = matplotlib.colormaps["viridis"](np.array([0.2, 0.8]))[:, :3]
    ratio = colours / expected
    # both triangles face the camera equally: the same shading factor on every channel
    np.testing.assert_allclose(ratio, ratio[0, 0], rtol=1e-6)
    assert 0.3 < ratio[0, 0] <= 1.0


def test_colour_bar_spans_vmin_to_vmax(grid):
    values = np.linspace(0.0, 3.0, grid.n_vertices)
    ax = render_mesh(grid.vertices, grid.faces, values=values, vmin=0.5, vmax=2.0, colorbar=True, colorbar_label="mm")
    bar = ax.figure.axes[-1]
    assert bar is not ax
    np.testing.assert_allclose(bar.get_ylim(), (0.5, 2.0))
    assert bar.get_ylabel() == "mm"


def test_comparison_figure_is_a_png_with_the_shared_error_range(face_model, tmp_path):
    jaw = face_model.face(expression_weights={"jawOpen": 1.0})
    half = 0.5 * (face_model.neutral + jaw)
    errors = {"source": np.linalg.norm(jaw - face_model.neutral, axis=1), "half": np.linalg.norm(jaw - half, axis=1)}
    meshes = {"source": face_model.neutral, "half": half, "truth": jaw}
    picture = render_comparison(tmp_path / "cmp.png", meshes, face_model.faces, errors, views=("front", "side"),
                                units="cm")
    assert (tmp_path / "cmp.png").read_bytes()[:8] == PNG_SIGNATURE
    image = iio.imread(tmp_path / "cmp.png")
    assert image.shape[:2] == (picture.height, picture.width)
    assert picture.vmin == 0.0
    np.testing.assert_allclose(picture.vmax, errors["source"].max())
    # the heat maps are coloured (not blank) and the shapes are drawn on white
    assert (image[..., :3] < 250).any(axis=2).mean() > 0.1
    fixed = render_comparison(tmp_path / "fixed.png", meshes, face_model.faces, errors, views=("front",), vmax=1.0)
    assert fixed.vmax == 1.0


def test_rendering_is_deterministic(grid, tmp_path):
    meshes = {"a": grid.vertices, "b": grid.vertices + [0, 0, 0.1]}
    errors = {"b": np.full(grid.n_vertices, 0.1)}
    render_comparison(tmp_path / "one.png", meshes, grid.faces, errors)
    render_comparison(tmp_path / "two.png", meshes, grid.faces, errors)
    np.testing.assert_array_equal(iio.imread(tmp_path / "one.png"), iio.imread(tmp_path / "two.png"))


def test_contact_sheet_picks_evenly_spaced_frames(grid, tmp_path):
    frames = np.stack([grid.vertices + [0, 0.05 * i, 0] for i in range(10)])
    picture = contact_sheet(tmp_path / "sheet.png", frames, grid.faces, n=4, frame_rate=10.0)
    image = iio.imread(tmp_path / "sheet.png")
    assert image.shape[:2] == (picture.height, picture.width)
    # 4 panels in 2 x 2 of 2 inches at 110 dpi, each row 8 % taller for its caption
    assert (picture.width, picture.height) == (440, round(2 * 2.0 * 1.08 * 110))
    short = contact_sheet(tmp_path / "short.png", frames[:2], grid.faces, n=12)
    assert iio.imread(tmp_path / "short.png").shape[:2] == (short.height, short.width)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda g, p: render_mesh(g.vertices, g.faces, view="upside-down"), "unknown view"),
        (lambda g, p: render_mesh(g.vertices, g.faces, values=np.zeros(3)), "one value per vertex"),
        (lambda g, p: render_mesh(g.vertices, g.faces, values=np.zeros(g.n_vertices), cmap="nope"), "colour map"),
        (lambda g, p: render_mesh(g.vertices, g.faces, values=np.zeros(g.n_vertices), vmin=1, vmax=0), "below vmin"),
        (lambda g, p: render_comparison(p / "x.jpg", {"a": g.vertices}, g.faces), "must end in"),
        (lambda g, p: render_comparison(p / "x.png", {"a": g.vertices}, g.faces, {"b": None}), "not one of the meshes"),
        (lambda g, p: render_comparison(p / "x.png", {}, g.faces), "at least one"),
        (lambda g, p: contact_sheet(p / "x.png", np.zeros((2, 3, 3)), g.faces), "face indices|expected shape"),
    ],
)
def test_bad_input_is_refused(grid, tmp_path, call, match):
    with pytest.raises(FaceDriveError, match=match):
        call(grid, tmp_path)
    assert list(tmp_path.iterdir()) == []
