"""The review page is one self-contained file: three.js, its licence and the GLB inside it."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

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
