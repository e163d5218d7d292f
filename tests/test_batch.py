"""facedrive batch: many takes on Dask distributed, each as animate would drive it (issue 10)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import facedrive as fd
from facedrive.cli import main
from facedrive.motion import load_bundled_take, write_c3d

pytest.importorskip("distributed", reason="facedrive batch needs dask[distributed] (pip install facedrive[batch])")

from facedrive.batch import read_manifest, run_batch  # noqa: E402


@pytest.fixture(scope="module")
def synthetic():
    return load_bundled_take()


@pytest.fixture
def inputs(tmp_path, synthetic, face_model):
    mesh = tmp_path / "head.obj"
    fd.save_mesh(mesh, face_model.mesh(synthetic.target_neutral(face_model)))
    for name, frames in (("a", slice(0, 30)), ("b", slice(30, 55)), ("c", slice(0, 20))):
        write_c3d(tmp_path / f"{name}.c3d", synthetic.take.select(frames=frames))
    (tmp_path / "map.json").write_text(json.dumps(synthetic.marker_map))
    (tmp_path / "broken.c3d").write_bytes(b"not a c3d file at all")
    return tmp_path


def _manifest(folder, rows, name="manifest.json"):
    path = folder / name
    path.write_text(json.dumps({"takes": rows}))
    return path


def _row(take, output, **options):
    return {"take": take, "mesh": "head.obj", "map": "map.json", "output": output, **options}


def _animate(capsys, folder, take, out, *extra):
    code = main(["animate", str(folder / "head.obj"), str(folder / take), "--map", str(folder / "map.json"),
                 "-o", str(out), *extra])
    assert code == 0, capsys.readouterr().err
    return np.load(out)["vertices"]


def test_a_batch_on_two_workers_matches_animate_and_isolates_a_broken_take(inputs, capsys):
    rows = [_row("a.c3d", "a.npz"), _row("b.c3d", "sub/b.npz", neutral_frames="0:5"),
            _row("broken.c3d", "broken.npz"), _row("c.c3d", "c.npz", beta=5, repose_head=True)]
    takes = read_manifest(_manifest(inputs, rows), inputs / "out")
    outcomes = run_batch(takes, inputs / "out", workers=2, processes=False)
    assert [o.ok for o in outcomes] == [True, True, False, True], [o.error for o in outcomes]
    assert "broken.c3d" in outcomes[2].error
    assert not (inputs / "out" / "broken.npz").exists()
    expected = {"a.npz": ("a.c3d",), "sub/b.npz": ("b.c3d", "--neutral-frames", "0:5"),
                "c.npz": ("c.c3d", "--beta", "5", "--repose")}
    for output, (take, *extra) in expected.items():
        alone = _animate(capsys, inputs, take, inputs / f"alone-{output.replace('/', '-')}", *extra)
        np.testing.assert_allclose(np.load(inputs / "out" / output)["vertices"], alone, rtol=0, atol=1e-5)
    assert outcomes[0].frames == 30 and outcomes[1].frames == 25


def test_takes_with_the_same_mesh_map_and_options_share_one_driver(inputs):
    rows = [_row("a.c3d", "a.npz"), _row("b.c3d", "b.npz"), _row("c.c3d", "c.npz", beta=5)]
    outcomes = run_batch(read_manifest(_manifest(inputs, rows), inputs / "out"), inputs / "out", workers=2,
                         processes=False)
    built = [o.setup_seconds > 0 for o in outcomes]
    assert sorted(built) == [False, True, True]  # a and b share one set-up, c (another beta) has its own
    assert sum("scatter" in o.timings for o in outcomes) == 2


def test_a_rerun_skips_finished_takes_and_the_cli_names_failures(inputs, capsys):
    rows = [_row("a.c3d", "a.npz"), _row("broken.c3d", "broken.npz")]
    manifest = _manifest(inputs, rows)
    out = inputs / "out"
    code = main(["batch", str(manifest), "-o", str(out), "--workers", "1"])
    stdout, stderr = capsys.readouterr()
    assert code == 2
    assert "broken.c3d" in stderr and "1 of 2 takes failed" in stderr
    assert "a.npz" in stdout and "Traceback" not in stderr
    stamp = (out / "a.npz").stat().st_mtime_ns
    outcomes = run_batch(read_manifest(manifest, out), out, workers=1, processes=False)
    assert outcomes[0].skipped and (out / "a.npz").stat().st_mtime_ns == stamp


def test_a_batch_on_worker_processes(inputs):
    rows = [_row("a.c3d", "a.npz"), _row("c.c3d", "c.npz")]
    outcomes = run_batch(read_manifest(_manifest(inputs, rows), inputs / "out"), inputs / "out", workers=2,
                         processes=True)
    assert all(o.ok for o in outcomes), [o.error for o in outcomes]
    assert np.load(inputs / "out" / "c.npz")["vertices"].shape == (20, 11248, 3)


def test_csv_manifests_read_like_json(inputs):
    (inputs / "m.csv").write_text("take,mesh,map,output,beta,stabilise\n"
                                  "a.c3d,head.obj,map.json,a.npz,5,false\n"
                                  "b.c3d,head.obj,map.json,b.npz,,true\n")
    a, b = read_manifest(inputs / "m.csv", inputs / "out")  # columns are the job's field names
    assert a.job.driver.params == {"beta": 5} and a.job.preparation.stabilise is False
    assert b.job.driver.params == {} and b.job.preparation.stabilise is True
    assert a.take == inputs / "a.c3d" and a.output == inputs / "out" / "a.npz"


@pytest.mark.parametrize(("rows", "message"), [
    ([{"take": "a.c3d", "mesh": "head.obj", "output": "a.npz"}], "take 0: no map"),
    ([_row("a.c3d", "a.npz", colour="red")], "unknown option 'colour'"),
    ([_row("a.c3d", "x.npz"), _row("b.c3d", "x.npz")], "as take 0 does"),
    ([_row("a.c3d", "a.npz", repose_head="perhaps")], "expected true or false"),
    ([_row("a.c3d", "a.npz", max_gap_frames=2.0)], "max_gap_frames must be an integer"),
    ([], "lists no take"),
])
def test_bad_manifests_are_refused_naming_the_row(inputs, rows, message):
    with pytest.raises(fd.FaceDriveError, match=message):
        read_manifest(_manifest(inputs, rows), inputs / "out")
