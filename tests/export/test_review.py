"""The review page is one self-contained file: three.js, its licence and the GLB inside it."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

import facedrive as fd
from facedrive.errors import FaceDriveError
from facedrive.export import write_glb, write_review_page


def test_page_embeds_three_js_its_licence_and_the_glb(grid, tmp_path):
    frames = grid.vertices + np.linspace(0, 1, 6)[:, None, None] * [0, 0, 0.2]
    write_glb(tmp_path / "a.glb", grid, frames, 24.0)
    page = write_review_page(tmp_path / "a.html", tmp_path / "a.glb")
    text = page.path.read_text()
    assert page.n_frames == 6 and page.n_markers == 0 and page.residual_rms is None
    imports = json.loads(re.search(r'<script type="importmap">(.*?)</script>', text, re.S).group(1))["imports"]
    assert set(imports) >= {"three", "three/core", "three/addons/GLTFLoader", "three/addons/OrbitControls"}
    assert all(url.startswith("data:text/javascript;base64,") for url in imports.values())
    three = base64.b64decode(imports["three"].split(",", 1)[1]).decode()
    assert "from 'three/core'" in three and "./three.core.js" not in three  # no relative import left
    assert "The MIT License" in text and "three.js authors" in text
    data = json.loads(re.search(r'<script type="application/json" id="facedrive-data">(.*?)</script>', text,
                                re.S).group(1))
    assert base64.b64decode(data["glb"]) == (tmp_path / "a.glb").read_bytes()
    assert data["frameRate"] == pytest.approx(24.0) and data["nFrames"] == 6
    # nothing is fetched: no URL a browser would load from the network
    assert not re.search(r'(src|href)="https?://', text)


def test_page_refuses_half_a_take_and_other_suffixes(grid, tmp_path):
    write_glb(tmp_path / "a.glb", grid, np.stack([grid.vertices] * 2), 24.0)
    with pytest.raises(FaceDriveError, match="--take and --map"):
        write_review_page(tmp_path / "a.html", tmp_path / "a.glb", take=tmp_path / "t.c3d")
    with pytest.raises(FaceDriveError, match="must end in .html"):
        write_review_page(tmp_path / "a.txt", tmp_path / "a.glb")
    with pytest.raises(FaceDriveError, match="no such file"):
        write_review_page(tmp_path / "b.html", tmp_path / "missing.glb")


def test_glb_whose_base64_spells_nan_and_missing_markers_survive_the_page(grid, tmp_path):
    # the page once wrote NaN markers as JSON by replacing "NaN" in its text, which also rewrote any "NaN" in the
    # GLB's base64 (a float GLB failed to load in three.js that way): find a GLB that spells it, check it survives
    for seed in range(200):
        rng = np.random.default_rng(seed)
        frames = grid.vertices + rng.normal(scale=0.05, size=(12, *grid.vertices.shape))
        write_glb(tmp_path / "a.glb", grid, frames, 24.0, encoding="float")
        if "NaN" in base64.b64encode((tmp_path / "a.glb").read_bytes()).decode():
            break
    else:
        pytest.fail("no test GLB spells NaN in base64")
    page = write_review_page(tmp_path / "a.html", tmp_path / "a.glb")
    text = page.path.read_text()
    data = json.loads(re.search(r'<script type="application/json" id="facedrive-data">(.*?)</script>', text,
                                re.S).group(1))
    assert base64.b64decode(data["glb"]) == (tmp_path / "a.glb").read_bytes()


def test_json_arrays_carry_missing_values_as_null():
    from facedrive.export.review import _json_array

    values = np.array([[1.23456789, np.nan], [np.inf, -2.0]])
    assert json.loads(json.dumps(_json_array(values), allow_nan=False)) == [[1.234568, None], [None, -2.0]]


def test_a_surface_point_map_needs_the_mesh_and_then_matches_the_vertex_map(tmp_path):
    # facedrive register writes maps of surface points, whose polygons the GLB does not keep
    from facedrive.cli import main
    from facedrive.mesh import load_mesh
    from facedrive.sampledata import write_sample_data

    sample = write_sample_data(tmp_path / "sample")
    glb = tmp_path / "take.glb"
    assert main(["animate", str(sample["neutral.obj"]), str(sample["take.c3d"]), "--map", str(sample["marker-map.json"]),
                 "--neutral-frames", "0:30", "-o", str(glb), "--quiet"]) == 0
    mesh = load_mesh(sample["neutral.obj"])
    vertex_map = json.loads(sample["marker-map.json"].read_text())
    points = {}
    for name, vertex in vertex_map.items():  # each marker as a one-hot point on a polygon around its vertex
        face = int(np.flatnonzero((mesh.faces == vertex).any(axis=1))[0])
        weights = (mesh.faces[face][mesh.faces[face] >= 0] == vertex).astype(float)
        points[name] = {"face": face, "weights": weights.tolist()}
    (tmp_path / "points.json").write_text(json.dumps(points))
    from facedrive.animate import TakePreparation, prepare_take

    def prepare(mesh, take, mapping, units):  # as the take was animated
        return prepare_take(mesh, take, mapping, TakePreparation(mesh_units=units, neutral_frames="0:30"))

    options = dict(take=sample["take.c3d"], prepare=prepare)
    with pytest.raises(FaceDriveError, match="surface points.*give --mesh"):
        write_review_page(tmp_path / "p.html", glb, marker_map=tmp_path / "points.json", **options)
    with pytest.raises(FaceDriveError, match="--mesh: has 3 vertices"):
        write_review_page(tmp_path / "p.html", glb, marker_map=tmp_path / "points.json",
                          mesh=fd.Mesh(np.eye(3), np.array([[0, 1, 2]])), **options)
    by_points = write_review_page(tmp_path / "p.html", glb, marker_map=tmp_path / "points.json", mesh=mesh, **options)
    by_vertices = write_review_page(tmp_path / "v.html", glb, marker_map=sample["marker-map.json"], mesh=mesh, **options)
    assert by_points.n_markers == by_vertices.n_markers == len(vertex_map)
    np.testing.assert_allclose(by_points.residual_rms, by_vertices.residual_rms, atol=1e-9)
    # without --mesh a vertex map is placed on the GLB's own (quantized) neutral: the same to the file's precision
    from_glb = write_review_page(tmp_path / "g.html", glb, marker_map=sample["marker-map.json"], **options)
    np.testing.assert_allclose(from_glb.residual_rms, by_vertices.residual_rms, atol=1e-3)
