"""Every path a command writes inside a folder it was given stays inside that folder (issue 17).

The class: a path that *data* names (a manifest row's ``output``, ``preview`` or any other
file it writes) is resolved after symlinks and must land inside OUTDIR, or the row is
refused by name before anything is written. The inputs a row reads resolve against the
manifest's folder, never the caller's. Commands that write fixed names into a folder
(``demo -o DIR``, ``sample-data -o DIR``) refuse a symlink planted at one of them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
from pathlib import Path

import pytest

import facedrive as fd
from facedrive.cli import build_parser, main
from facedrive.files import confined_output


batch = pytest.importorskip("facedrive.batch")


def _escapes(tmp_path: Path, ext: str = ".npz") -> dict:
    """Ways a relative-looking output can lead out of OUTDIR (OUTDIR = tmp_path/out, outside = tmp_path/outside)."""
    out, outside = tmp_path / "out", tmp_path / "outside"
    out.mkdir()
    outside.mkdir()
    (out / "linked").symlink_to(outside, target_is_directory=True)
    (out / "deep").mkdir()
    (out / "deep" / "up").symlink_to("../..", target_is_directory=True)
    (out / f"planted{ext}").symlink_to(outside / f"victim{ext}")
    (out / f"inner{ext}").symlink_to(out / "deep" / f"real{ext}")  # even a link that stays inside is not followed
    return {
        "parent": f"../escaped{ext}",
        "climb": f"deep/../../escaped{ext}",
        "absolute": str(outside / f"escaped{ext}"),
        "home": f"~/escaped{ext}",
        "symlinked folder": f"linked/escaped{ext}",
        "symlink climbing": f"deep/up/escaped{ext}",
        "planted output": f"planted{ext}",
        "link inside": f"inner{ext}",
        "folder itself": ".",
        "empty": " ",
    }


def snapshot(folder: Path) -> dict:
    """Every entry under ``folder``: links as their targets (never followed), files by their bytes."""
    state = {}
    for root, dirs, names in os.walk(folder):
        for name in dirs + names:
            path = Path(root) / name
            key = str(path.relative_to(folder))
            state[key] = (f"-> {os.readlink(path)}" if path.is_symlink() else "dir" if path.is_dir()
                          else path.read_bytes())
    return state


CASES = ["parent", "climb", "absolute", "home", "symlinked folder", "symlink climbing", "planted output",
         "link inside", "folder itself", "empty"]


@pytest.mark.parametrize("case", CASES)
def test_confined_output_refuses_every_way_out(tmp_path, case):
    value = _escapes(tmp_path)[case]
    with pytest.raises(fd.FaceDriveError, match=r"^the row's output "):
        confined_output(tmp_path / "out", value, what="the row's output")


def test_confined_output_accepts_what_stays_inside(tmp_path):
    out = tmp_path / "out"
    (out / "sub").mkdir(parents=True)
    for value in ("a.npz", "sub/a.npz", "new/deeper/a.npz", "sub/../b.npz", "./c.npz"):
        target = confined_output(out, value, what="output")
        assert out.resolve() in target.parents


def _write_manifest(folder: Path, rows: list[dict]) -> Path:
    path = folder / "manifest.json"
    path.write_text(json.dumps({"takes": rows}))
    return path


def _row(**extra):
    return {"take": "a.c3d", "mesh": "head.obj", "map": "map.json", "output": "ok.npz", **extra}


@pytest.mark.parametrize("key", ["output", *batch.OUTPUT_FILE_OPTIONS])
@pytest.mark.parametrize("case", CASES)
def test_a_manifest_row_writing_outside_outdir_is_refused_by_name(tmp_path, capsys, key, case):
    value = _escapes(tmp_path, ".npz" if key == "output" else ".png")[case]
    manifest = _write_manifest(tmp_path, [_row(), {**_row(output="second.npz"), key: value}])
    before = snapshot(tmp_path)
    with pytest.raises(fd.FaceDriveError, match=rf"manifest.json: take 1: {key} "):
        batch.read_manifest(manifest, tmp_path / "out")
    # and from the command line: exit 2, one line naming the row, nothing written anywhere
    assert main(["batch", str(manifest), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"take 1: {key}" in err, err
    assert snapshot(tmp_path) == before


def test_every_animate_option_that_names_a_file_is_an_input_or_an_output_of_batch():
    # a new file option of animate must be classified, or a manifest would resolve it against the caller's folder
    naming_files = set()
    subcommands = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for action in subcommands.choices["animate"]._actions:
        long = [o[2:].replace("-", "_") for o in action.option_strings if o.startswith("--")]
        if not long or isinstance(action, (argparse._StoreTrueAction, argparse._HelpAction)):
            continue
        if action.metavar and re.search(r"FILE|DIR|RIG|MAP|\.[a-z]+", str(action.metavar)):
            naming_files.add(long[0])
    naming_files -= {"map", "output"}  # the manifest's own columns
    assert naming_files, "the metavar convention changed: update this test"
    classified = set(batch.INPUT_FILE_OPTIONS) | set(batch.OUTPUT_FILE_OPTIONS)
    assert naming_files <= classified, naming_files - classified


@pytest.mark.parametrize("key", sorted(batch.INPUT_FILE_OPTIONS))
def test_input_file_options_resolve_against_the_manifest_folder_not_the_callers(tmp_path, monkeypatch, key):
    manifests, elsewhere = tmp_path / "manifests", tmp_path / "cwd"
    manifests.mkdir()
    elsewhere.mkdir()
    (elsewhere / "data.txt").write_text('{"wrong": ["the caller\'s folder"]}')
    (manifests / "data.txt").write_text('{"right": ["the manifest\'s folder"]}')
    monkeypatch.chdir(elsewhere)
    extra = {"rig": {"output": "ok.glb"}, "regions": {"retarget": "region"}}.get(key, {})
    path = _write_manifest(manifests, [_row(**{key: "data.txt", **extra})])
    [take] = batch.read_manifest(path, tmp_path / "out")
    job = take.job  # what the take's run reads
    value = {"anchors": job.preparation.anchors, "regions": job.preparation.regions, "rig": job.output.rig,
             "prior": job.prior}[key]
    if key == "regions":  # read from the manifest's folder at once
        assert value == {"right": ["the manifest's folder"]}
    else:
        assert Path(value) == manifests / "data.txt"
    for keyword in batch.INPUT_FILE_OPTIONS[key]:  # "auto", "none" stay keywords
        [take] = batch.read_manifest(_write_manifest(manifests, [_row(**{key: keyword, **extra})]), tmp_path / "out")
        assert dict(take.options)[key] == keyword


def test_a_symlink_planted_after_the_manifest_was_read_is_refused_at_write_time(tmp_path):
    (tmp_path / "outside").mkdir()
    path = _write_manifest(tmp_path, [_row(output="sub/a.npz")])
    (tmp_path / "out" / "sub").mkdir(parents=True)
    [take] = batch.read_manifest(path, tmp_path / "out")
    os.rmdir(tmp_path / "out" / "sub")
    (tmp_path / "out" / "sub").symlink_to(tmp_path / "outside", target_is_directory=True)
    outcome = batch._drive_one(take, driver=None)
    assert not outcome.ok and "no longer lies where the manifest put it" in outcome.error
    assert list((tmp_path / "outside").iterdir()) == []


@pytest.mark.parametrize("command, name", [("sample-data", "take.c3d"), ("sample-data", "README.txt"),
                                           ("demo", "summary.json")])
def test_a_symlink_planted_in_a_commands_output_folder_is_refused(tmp_path, capsys, command, name):
    folder, victim = tmp_path / "out", tmp_path / "victim.txt"
    folder.mkdir()
    victim.write_text("precious")
    (folder / name).symlink_to(victim)
    if command == "demo":  # demo writes its fixed names through the same check: test the check, not the whole demo
        from facedrive.demo import _inside

        with pytest.raises(fd.FaceDriveError, match=f"-o {folder}:"):
            _inside(folder, name)
    else:
        assert main([command, "-o", str(folder)]) == 2
        assert "symbolic link" in capsys.readouterr().err
    assert victim.read_text() == "precious"


@pytest.mark.parametrize("key", ["take", "mesh", "map", "output", *batch.OUTPUT_FILE_OPTIONS, "rig", "prior"])
@pytest.mark.parametrize("value", [5, 2.5, True, None, ["a.npz"], {"path": "a.npz"}])
def test_a_manifest_file_field_that_is_not_a_string_is_refused_by_name(tmp_path, key, value):
    """JSON gives numbers, lists and objects too: a file field takes a string, never str(5) as a folder '5'."""
    manifest = _write_manifest(tmp_path, [_row(), {**_row(output="second.npz"), key: value}])
    if value is None and key in ("take", "mesh", "map", "output"):
        match = rf"take 1: no {key}"
    elif value is None:
        match = rf"take 1: {key}: expected a file name"
    else:
        match = rf"take 1: {key}: expected a file name \(a string\), got {type(value).__name__}"
    with pytest.raises(fd.FaceDriveError, match=match):
        batch.read_manifest(manifest, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_csv_manifest_saved_with_a_byte_order_mark_reads(tmp_path):
    """Spreadsheets save UTF-8 CSV with a BOM: the first column is still 'take', not '\\ufefftake'."""
    manifest = tmp_path / "manifest.csv"
    manifest.write_text("\ufefftake,mesh,map,output\na.c3d,head.obj,map.json,ok.npz\n", encoding="utf-8")
    (take,) = batch.read_manifest(manifest, tmp_path / "out")
    assert take.take == tmp_path / "a.c3d" and take.output.name == "ok.npz"
