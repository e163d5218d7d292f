"""The outputs in real clients: Blender 3.4 (Debian), three.js in headless Chromium, usd-core.

Each test skips, saying why, where its client is not installed (.ci/run installs them with
apt-get and pip).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from facedrive.cli import main
from facedrive.export import read_glb, write_glb, write_point_cache
from tests.export.test_gltf import _hard_face_take

BLENDER = shutil.which("blender")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

# the flags a headless Chromium needs here: no sandbox (root), no GPU (software WebGL),
# nothing that reaches out to the network, a fresh profile every time
_CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                   "--disable-background-networking", "--disable-component-update", "--disable-sync",
                   "--enable-unsafe-swiftshader", "--window-size=640,640"]

_BLENDER_DUMP = """
import runpy, sys
import numpy as np
import bpy
script, glb, out = sys.argv[sys.argv.index("--") + 1:]
objects = runpy.run_path(script, run_name="facedrive_import")["import_facedrive_glb"](glb)
scene = bpy.context.scene
mesh = [o for o in objects if o.type == "MESH"][0]
frames = [scene.frame_start, (scene.frame_start + scene.frame_end) // 2, scene.frame_end]
positions = []
for frame in frames:
    scene.frame_set(frame)
    evaluated = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
    data = evaluated.to_mesh()
    co = np.empty(3 * len(data.vertices))
    data.vertices.foreach_get("co", co)
    world = np.array(evaluated.matrix_world)
    positions.append(co.reshape(-1, 3) @ world[:3, :3].T + world[:3, 3])
    evaluated.to_mesh_clear()
np.savez(out, frames=np.array(frames), positions=np.array(positions), start=scene.frame_start, end=scene.frame_end,
         fps=scene.render.fps / scene.render.fps_base)
"""


@pytest.fixture(scope="module")
def take_outputs(tmp_path_factory, face_model):
    """A 48-frame noisy face take with a rare bump at 29.97 fps as GLB (both encodings, the default basis) and the
    exact NPZ cache."""
    folder = tmp_path_factory.mktemp("clients")
    frames = _hard_face_take(face_model)
    mesh = face_model.mesh()
    reports = {enc: write_glb(folder / f"{enc}.glb", mesh, frames, 29.97, meters_per_unit=0.01, encoding=enc)
               for enc in ("quantized", "float")}
    write_point_cache(folder / "exact.npz", mesh, frames, 29.97)
    return folder, frames, reports


@pytest.mark.skipif(BLENDER is None, reason="Blender is not installed (Debian: apt-get install blender)")
@pytest.mark.parametrize("encoding", ["quantized", "float"])
def test_blender_imports_the_glb_at_the_take_rate_and_matches_the_point_cache(take_outputs, encoding, capsys):
    folder, frames, reports = take_outputs
    script = folder / "facedrive_import.py"
    assert main(["blender-import-script", "-o", str(script)]) == 0
    capsys.readouterr()
    dump = folder / "dump.py"
    dump.write_text(_BLENDER_DUMP)
    out = folder / f"blender-{encoding}.npz"
    run = subprocess.run([BLENDER, "-b", "--factory-startup", "--python", str(dump), "--", str(script),
                          str(folder / f"{encoding}.glb"), str(out)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and out.is_file(), run.stdout[-2000:] + run.stderr[-2000:]
    blender = np.load(out)
    # the factory 24 fps would resample the take and 1-250 would overrun it: both set from the file
    assert blender["fps"] == pytest.approx(29.97, abs=1e-3)
    assert (int(blender["start"]), int(blender["end"])) == (0, len(frames) - 1)
    exact = np.load(folder / "exact.npz")["vertices"]
    n = frames.shape[1]
    glb = read_glb(folder / f"{encoding}.glb")
    for frame, world in zip(blender["frames"], blender["positions"], strict=True):
        # Blender is Z up in metres: back to the mesh's Y-up centimetres; glTF vertex order kept
        positions = np.stack([world[:, 0], world[:, 2], -world[:, 1]], axis=1) / 0.01
        assert len(positions) == len(glb.positions)
        np.testing.assert_allclose(positions, glb.frames[frame], atol=1e-4)  # Blender = the file
        error = np.linalg.norm(positions[:n] - exact[frame], axis=1).max()
        assert error <= reports[encoding].max_error + 1e-4  # the file = the exact cache, to its reported error
        assert error <= 0.1  # the default basis: within 1 mm at every frame


def _chromium(page: Path, profile: Path, *extra: str, budget_ms: int = 5000) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, *_CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                           f"--virtual-time-budget={budget_ms}",
                           "--enable-logging=stderr", "--v=0", *extra], capture_output=True, text=True, timeout=180)


def _page_report(run: subprocess.CompletedProcess) -> dict:
    found = re.search(r'<pre id="report"[^>]*>([^<]*)</pre>', run.stdout)
    assert found, run.stdout[-2000:] + run.stderr[-2000:]
    return json.loads(found.group(1).replace("&quot;", '"'))


def _console_errors(log: str) -> list[str]:
    lines = [line for line in log.splitlines() if "CONSOLE" in line and "GL Driver Message" not in line]
    return [line for line in lines if re.search(r"ERROR:CONSOLE|Uncaught|Error", line)]


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
def test_review_page_plays_in_headless_chromium(tmp_path, capsys):
    from facedrive.sampledata import write_sample_data

    sample = write_sample_data(tmp_path / "sample")
    glb, page = tmp_path / "take.glb", tmp_path / "review.html"
    take, marker_map = sample["take.c3d"], sample["marker-map.json"]
    assert main(["animate", str(sample["neutral.obj"]), str(take), "--map", str(marker_map), "--anchors",
                 str(sample["anchors.txt"]), "--neutral-frames", "0:30", "-o", str(glb), "--quiet"]) == 0
    assert main(["view", str(glb), "--take", str(take), "--map", str(marker_map), "--neutral-frames", "0:30",
                 "-o", str(page), "--quiet"]) == 0
    capsys.readouterr()
    text = page.read_text()
    assert "http://" not in text.split("<body>")[1].split("<script type=\"module\">")[0]  # nothing fetched
    shots = {}
    for seconds in (0.5, 4.0, 8.5):
        shot = tmp_path / f"shot-{seconds}.png"
        # one launch a time: headless Chromium writes the screenshot and dumps the DOM of the same page
        run = _chromium(page, tmp_path / f"profile-{seconds}", f"--screenshot={shot}", "--dump-dom",
                        f"{page.as_uri()}#t={seconds}")
        assert shot.is_file(), run.stderr[-3000:]
        assert not _console_errors(run.stderr), _console_errors(run.stderr)
        import imageio.v3 as iio

        shots[seconds] = iio.imread(shot)[:, :, :3].astype(np.int16)
        state = _page_report(run)
        assert state["ready"] and state["errors"] == [] and state["markers"] == 100
        assert state["frame"] == round(seconds * 30)
        assert state["morphTargets"] == len(read_glb(glb).target_names)
    # the face (upper part of the page) changes between the three times
    face = slice(40, 480)
    for a, b in ((0.5, 4.0), (4.0, 8.5), (0.5, 8.5)):
        assert (np.abs(shots[a][face] - shots[b][face]).max(axis=2) > 30).sum() > 200, (a, b)
    # playing moves the clock forward on its own (1 s of virtual time: less than the 10 s take). How far it
    # gets depends on how fast software WebGL draws on this machine (0.23 s was seen on a busy one), so only
    # the direction is checked, not the distance
    state = _page_report(_chromium(page, tmp_path / "dom-play", "--dump-dom", f"{page.as_uri()}#play", budget_ms=1000))
    assert state["ready"] and state["errors"] == [] and 0.0 < state["time"] < 9.9


def test_usd_core_reads_every_frame_exactly(take_outputs, tmp_path):
    pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core)")
    from pxr import Usd, UsdGeom

    from facedrive.datasets import load_face_model
    from facedrive.export import read_usd, write_usd

    _, frames, _ = take_outputs
    mesh = load_face_model().mesh()
    for suffix in (".usdc", ".usda"):
        path = tmp_path / f"take{suffix}"
        write_usd(path, mesh, frames, 29.97)
        back, rate = read_usd(path)
        np.testing.assert_array_equal(back, frames.astype(np.float32))
        stage = Usd.Stage.Open(str(path))
        assert rate == pytest.approx(29.97) and stage.GetFramesPerSecond() == pytest.approx(29.97)
        assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, len(frames) - 1)
        assert UsdGeom.GetStageMetersPerUnit(stage) == 0.01 and UsdGeom.GetStageUpAxis(stage) == "Y"
        face = UsdGeom.Mesh(stage.GetPrimAtPath("/facedrive/face"))
        counts = np.asarray(face.GetFaceVertexCountsAttr().Get())
        assert len(counts) == len(mesh.faces) and set(counts.tolist()) <= {3, 4}  # quads stay quads
        st = UsdGeom.PrimvarsAPI(face).GetPrimvar("st")
        assert st.GetInterpolation() == "faceVarying" and len(st.Get()) == len(mesh.uv)


def test_usd_without_usd_core_is_a_clear_error(monkeypatch, tmp_path, grid):
    import builtins

    from facedrive.errors import FaceDriveError
    from facedrive.export import write_usd

    real_import = builtins.__import__

    def no_pxr(name, *args, **kwargs):
        if name == "pxr" or name.startswith("pxr."):
            raise ImportError("no pxr")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pxr)
    with pytest.raises(FaceDriveError, match="usd-core"):
        write_usd(tmp_path / "x.usdc", grid, np.stack([grid.vertices] * 2), 30.0)
    assert list(tmp_path.iterdir()) == []


if os.environ.get("CI") and (BLENDER is None or CHROMIUM is None):  # pragma: no cover - a CI without its clients
    print("facedrive: Blender or Chromium missing on CI; .ci/run installs them with apt-get")


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
def test_float_glb_loads_and_plays_in_three_js(tmp_path, capsys):
    # a float GLB once failed in three.js: the page's data lost its "NaN" letters (see test_review.py)
    from facedrive.sampledata import write_sample_data

    sample = write_sample_data(tmp_path / "sample")
    glb, page = tmp_path / "take.glb", tmp_path / "review.html"
    assert main(["animate", str(sample["neutral.obj"]), str(sample["take.c3d"]), "--map", str(sample["marker-map.json"]),
                 "--neutral-frames", "0:30", "-o", str(glb), "--glb-encoding", "float", "--quiet"]) == 0
    assert main(["view", str(glb), "-o", str(page), "--quiet"]) == 0
    capsys.readouterr()
    state = _page_report(_chromium(page, tmp_path / "dom", "--dump-dom", f"{page.as_uri()}#t=4.0"))
    assert state["ready"] and state["errors"] == [] and state["frame"] == 120
    assert state["morphTargets"] == len(read_glb(glb).target_names) > 0
    assert state["duration"] == pytest.approx(299 / 30, abs=1e-3)
