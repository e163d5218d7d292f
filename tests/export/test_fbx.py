"""FBX through Blender's exporter, read back by Blender's importer and by ufbx, an independent FBX reader.

The Blender tests skip where Blender is not installed (.ci/run installs it with python3-numpy);
the ufbx test where the ufbx package is not (it is in the test extras).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.export import read_point_cache, write_point_cache
from facedrive.export.fbx import find_blender, write_fbx, write_morph_fbx
from facedrive.export.gltf import morph_basis, noise_scale
from tests.export.test_gltf import _hard_face_take

BLENDER = shutil.which("blender")
needs_blender = pytest.mark.skipif(BLENDER is None, reason="Blender is not installed "
                                                           "(Debian: apt-get install blender python3-numpy)")

# every frame of the imported take, evaluated by Blender, in world space; the corner UVs
_BLENDER_DUMP = """
import runpy, sys
import numpy as np
import bpy
script, take, out = sys.argv[sys.argv.index("--") + 1:]
objects = runpy.run_path(script, run_name="facedrive_import")["import_facedrive"](take)
scene = bpy.context.scene
mesh = [o for o in objects if o.type == "MESH"][0]
frames = list(range(scene.frame_start, scene.frame_end + 1))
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
loops = np.empty(len(mesh.data.loops), dtype=np.int64)
mesh.data.loops.foreach_get("vertex_index", loops)
uv = np.empty(2 * len(mesh.data.loops))
mesh.data.uv_layers[0].data.foreach_get("uv", uv)
np.savez(out, frames=np.array(frames), positions=np.array(positions), start=scene.frame_start, end=scene.frame_end,
         fps=scene.render.fps / scene.render.fps_base, loops=loops, uv=uv.reshape(-1, 2),
         names=np.array([k.name for k in mesh.data.shape_keys.key_blocks[1:]]))
"""


@pytest.fixture(scope="module")
def takes(tmp_path_factory, face_model):
    """A 48-frame noisy face take with a rare bump at 29.97 fps as FBX with the GLB's basis, a rig take at 24 fps as
    FBX, and the caches."""
    if BLENDER is None:
        pytest.skip("Blender is not installed (Debian: apt-get install blender python3-numpy)")
    folder = tmp_path_factory.mktemp("fbx")
    mesh = face_model.mesh()
    # rounded as the float32 cache keeps it, so a basis computed from the cache is the writer's
    frames = _hard_face_take(face_model).astype(np.float32).astype(np.float64)
    write_point_cache(folder / "exact.npz", mesh, frames, 29.97)
    basis_report = write_fbx(folder / "basis.fbx", mesh, frames, 29.97, meters_per_unit=0.01)
    rng = np.random.default_rng(7)
    rig_weights = rng.uniform(0.0, 1.0, (20, len(face_model.expression_names))) ** 3
    rig_frames = mesh.vertices + np.tensordot(rig_weights, face_model.expressions, axes=1)
    write_point_cache(folder / "rig-exact.npz", mesh, rig_frames, 24.0)
    rig_report = write_morph_fbx(folder / "rig.fbx", mesh, face_model.expressions, rig_weights, 24.0,
                                 target_names=face_model.expression_names, meters_per_unit=0.01, frames=rig_frames)
    return folder, mesh, basis_report, rig_report


def _blender_import(folder, take, capsys):
    from facedrive.cli import main

    script = folder / "facedrive_import.py"
    if not script.exists():
        assert main(["blender-import-script", "-o", str(script)]) == 0
        capsys.readouterr()
    dump = folder / "dump.py"
    dump.write_text(_BLENDER_DUMP)
    out = folder / f"{take}.blender.npz"
    run = subprocess.run([BLENDER, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(dump), "--",
                          str(script), str(folder / take), str(out)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0 and out.is_file(), run.stdout[-2000:] + run.stderr[-2000:]
    return np.load(out)


def _mesh_coordinates(world: np.ndarray) -> np.ndarray:
    """Blender's Z-up metres back to the mesh's Y-up centimetres."""
    return np.stack([world[..., 0], world[..., 2], -world[..., 1]], axis=-1) / 0.01


@needs_blender
def test_blender_reimports_the_basis_fbx_at_the_take_rate_within_0_1_cm_of_the_exact_cache(takes, capsys):
    folder, mesh, report, _ = takes
    exact, _, rate = read_point_cache(folder / "exact.npz")
    blender = _blender_import(folder, "basis.fbx", capsys)
    assert blender["fps"] == pytest.approx(29.97, abs=1e-3)
    assert (int(blender["start"]), int(blender["end"])) == (0, len(exact) - 1)  # every frame, none added
    positions = _mesh_coordinates(blender["positions"])
    assert positions.shape == exact.shape  # one Blender vertex per file vertex: UVs per corner, no seam copies
    error = np.linalg.norm(positions - exact, axis=2)
    assert error.max() <= 0.1 and error.max() <= report.max_error + 1e-4  # every vertex of every frame
    assert report.error_bound == pytest.approx(0.1)
    # a basis cut at the noise scale (RMS) would leave the bump out, above 0.1 cm
    cut = morph_basis(mesh, exact, error_scale=noise_scale(exact), max_error=np.inf)
    assert np.linalg.norm(mesh.vertices + np.tensordot(cut.weights, cut.targets, axes=1) - exact, axis=2).max() > 0.1
    # the file is the GLB's basis, to float rounding: Blender rebuilds what morph_basis computed
    basis = morph_basis(mesh, exact, meters_per_unit=0.01)
    rebuilt = mesh.vertices + np.tensordot(basis.weights, basis.targets, axes=1)
    np.testing.assert_allclose(positions, rebuilt, atol=1e-4)
    assert tuple(blender["names"]) == basis.names
    # UVs kept per corner, in the mesh's polygon order
    used = mesh.faces >= 0
    np.testing.assert_array_equal(blender["loops"], mesh.faces[used])
    np.testing.assert_allclose(blender["uv"], mesh.uv[mesh.face_uv[used]], atol=1e-6)


@needs_blender
def test_blender_reimports_the_rig_fbx_exact_to_float_rounding(takes, capsys):
    folder, mesh, _, report = takes
    exact, _, rate = read_point_cache(folder / "rig-exact.npz")
    blender = _blender_import(folder, "rig.fbx", capsys)
    assert blender["fps"] == pytest.approx(24.0)
    assert (int(blender["start"]), int(blender["end"])) == (0, len(exact) - 1)
    positions = _mesh_coordinates(blender["positions"])
    # exact to float rounding: float32 shapes, weights and caches at coordinates up to ~20 cm, and Blender's exporter,
    # which leaves out a shape's offset at a vertex where it is below 1e-6 of the coordinate (measured: 0.94 um)
    assert np.abs(positions - exact).max() <= 2e-4  # cm
    assert report.max_error <= 2e-6 * np.abs(mesh.vertices).max()


UFBX_READER = Path(__file__).with_name("ufbx_read.py")


def _read_with_ufbx(path, n_frames: int) -> dict:
    """What ufbx reads in an FBX (tests/export/ufbx_read.py, in a process of its own: see there why)."""
    out = path.with_suffix(".ufbx.npz")
    run = subprocess.run([sys.executable, str(UFBX_READER), str(path), str(n_frames), str(out)], capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0 and out.is_file(), run.stderr[-2000:]
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


def test_ufbx_reads_the_fbx_geometry_uvs_weight_curves_and_rate(takes):
    pytest.importorskip("ufbx", reason="ufbx (pip install ufbx) reads FBX without Blender")
    folder, mesh, report, _ = takes
    used = mesh.faces >= 0
    for take, cache, tolerance in (("basis.fbx", "exact.npz", report.max_error + 1e-4),
                                   ("rig.fbx", "rig-exact.npz", 2e-4)):
        exact, _, rate = read_point_cache(folder / cache)
        fbx = _read_with_ufbx(folder / take, len(exact))
        assert fbx["unit_meters"] == pytest.approx(0.01)  # FBX centimetres, as the mesh
        assert fbx["fps"] == pytest.approx(rate, rel=1e-6)
        n_frames = int(round((fbx["time_end"] - fbx["time_begin"]) * rate)) + 1
        assert (float(fbx["time_begin"]), n_frames) == (0.0, len(exact))
        # the file's geometry is the mesh's own coordinates, in file vertex order, under an identity node
        np.testing.assert_allclose(fbx["scale"], 1.0)
        assert abs(fbx["rotation_w"]) == pytest.approx(1.0)
        np.testing.assert_allclose(fbx["vertices"], mesh.vertices, atol=1e-5)
        record = json.loads(str(fbx["record"]))  # what the import script checks the vertex order with
        assert record["vertices"] == mesh.n_vertices
        for index, *position in record["probe"]:
            np.testing.assert_allclose(fbx["vertices"][index], position, atol=1e-5)
        positions = fbx["vertices"] + np.tensordot(fbx["weights"], fbx["offsets"], axes=1)
        assert np.linalg.norm(positions - exact, axis=2).max() <= tolerance, take
        np.testing.assert_allclose(fbx["corner_uv"], mesh.uv[mesh.face_uv[used]], atol=1e-6)


def test_without_blender_the_writer_says_how_to_get_it_and_writes_nothing(tmp_path, monkeypatch, trigrid):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    frames = np.stack([trigrid.vertices, trigrid.vertices + 0.1])
    with pytest.raises(FaceDriveError, match=r"apt-get install blender python3-numpy.*--blender PATH"):
        write_fbx(tmp_path / "take.fbx", trigrid, frames, 30.0)
    with pytest.raises(FaceDriveError, match="--blender /no/blender: not an executable"):
        find_blender("/no/blender")
    assert list(tmp_path.iterdir()) == []


def test_blender_without_numpy_is_refused_with_the_package_to_install(tmp_path):
    fake = tmp_path / "blender"
    fake.write_text("#!/bin/sh\necho \"ModuleNotFoundError: No module named 'numpy'\" >&2\nexit 2\n")
    fake.chmod(0o755)
    with pytest.raises(FaceDriveError, match="cannot import numpy .apt-get install blender python3-numpy"):
        find_blender(fake, check_numpy=True)


def test_shape_names_blender_cannot_keep_are_refused_before_blender_runs(tmp_path, trigrid):
    lift = np.ones((1, trigrid.n_vertices, 3))
    for bad in ("Basis", "x" * 64, "tab\there", ""):
        with pytest.raises(FaceDriveError, match="target_names"):
            write_morph_fbx(tmp_path / "x.fbx", trigrid, lift, [[1.0]], 30.0, target_names=[bad],
                            blender="/no/blender")
    with pytest.raises(FaceDriveError, match="occurs twice"):
        write_morph_fbx(tmp_path / "x.fbx", trigrid, np.concatenate([lift, lift]), [[1.0, 0.5]], 30.0,
                        target_names=["a", "a"])
    assert list(tmp_path.iterdir()) == []


def test_animate_without_blender_exits_2_before_the_take_is_driven(tmp_path, monkeypatch, capsys):
    import facedrive.animate
    from facedrive.cli import main
    from facedrive.sampledata import write_sample_data

    sample = write_sample_data(tmp_path / "sample")

    def never(*args, **kwargs):
        raise AssertionError("the take was driven before Blender was looked for")

    monkeypatch.setattr(facedrive.animate, "animate_take", never)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    code = main(["animate", str(sample["neutral.obj"]), str(sample["take.c3d"]), "--map",
                 str(sample["marker-map.json"]), "-o", str(tmp_path / "take.fbx")])
    err = capsys.readouterr().err
    assert code == 2 and "apt-get install blender python3-numpy" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "take.fbx").exists()
    code = main(["animate", str(sample["neutral.obj"]), str(sample["take.c3d"]), "--map",
                 str(sample["marker-map.json"]), "-o", str(tmp_path / "take.glb"), "--blender", "/x"])
    assert code == 2 and "--blender: applies to FBX output only" in capsys.readouterr().err


@needs_blender
def test_a_relative_output_path_lands_where_it_was_asked(tmp_path, monkeypatch):
    # Blender runs in a scratch folder: the output it is given must not be relative to it (README writes -o take.fbx)
    from tests.helpers import tri_grid

    mesh = tri_grid(4, 3)
    frames = np.stack([mesh.vertices + [0.0, 0.01 * i, 0.0] for i in range(3)])
    monkeypatch.chdir(tmp_path)
    write_fbx("relative.fbx", mesh, frames, 30.0)
    assert (tmp_path / "relative.fbx").stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["relative.fbx"]
