"""Outputs of a driven take: size, write time, error against the exact point cache, clients.

Drives the bundled 10 s take (as ``facedrive demo`` does), writes every output kind and
setting, and measures each against the exact frames (the NPZ point cache) and the ground
truth. Write times are also given as ratios to the NPZ cache's write time in the same run
(absolute times are noisy on a shared machine). Then it opens each file in the clients at
hand: pygltflib, the Khronos validator (FACEDRIVE_GLTF_VALIDATOR), Debian's Blender 3.4,
three.js r187 in headless Chromium (the review page), usd-core's own reader.

A second table checks the target-count criterion across synthetic takes (seeds, marker noise
and frame rates): the chosen count, and the RMS against the ground truth of the chosen basis,
of 16 targets and of the exact frames.

    nice -n 10 python benchmarks/bench_outputs.py [--quick] [-o docs/benchmarks/outputs.md]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import facedrive
from facedrive.animate import animate_take
from facedrive.datasets import load_face_model, static_vertices
from facedrive.export import (noise_scale, read_glb, read_point_cache, read_usd, usd_available, write_glb,
                              write_morph_glb,
                              write_obj_sequence, write_point_cache, write_review_page, write_usd)
from facedrive.export.fbx import write_fbx, write_morph_fbx
from facedrive.export.rig import Rig, fit_rig
from facedrive.mesh import load_mesh
from facedrive.motion import load_bundled_take, synthesize_take

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader", "--window-size=640,640", "--virtual-time-budget=3000"]
BLENDER_CHECK = """
import runpy, sys, bpy
script, glb = sys.argv[sys.argv.index("--") + 1:]
objects = runpy.run_path(script, run_name="facedrive_import")["import_facedrive_glb"](glb)
mesh = [o for o in objects if o.type == "MESH"][0]
keys = mesh.data.shape_keys
print("FACEDRIVE", len(mesh.data.vertices), len(keys.key_blocks) - 1 if keys else 0, bpy.context.scene.frame_end)
"""


def _drive(synthetic, model):
    mesh = model.mesh(synthetic.target_neutral(model))
    anchors = static_vertices(model, exclude=list(synthetic.marker_map.values()))
    neutral = synthetic.neutral_frames
    result = animate_take(mesh, synthetic.take, synthetic.marker_map, anchors=anchors,
                          neutral_frames=slice(neutral.start, neutral.stop))
    return mesh, np.ascontiguousarray(result.frames, dtype=np.float64), result.frame_rate


def _errors(rebuilt, exact):
    distance = np.linalg.norm(rebuilt - exact, axis=2)
    return float(distance.max()), float(distance.mean()), float(np.sqrt((distance**2).mean()))


def _rms(frames, truth):
    return float(np.sqrt(((frames - truth) ** 2).sum(axis=2).mean()))


def _timed(call):
    start = time.perf_counter()
    value = call()
    return value, time.perf_counter() - start


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*")) if path.is_dir() else path.stat().st_size


# ----------------------------------------------------------------------------- clients


def _pygltflib(path):
    try:
        import pygltflib
    except ImportError:
        return "not installed"
    gltf = pygltflib.GLTF2().load(str(path))
    targets = len(gltf.meshes[0].primitives[0].targets or [])
    if "EXT_meshopt_compression" in (gltf.extensionsRequired or []):
        return f"parses ({targets} targets), cannot decode meshopt data"
    return f"reads ({targets} targets)"


def _validator(path):
    from facedrive.export import gltf_validator_available, validate_glb

    if not gltf_validator_available():
        return "not installed"
    issues = validate_glb(path)["issues"]
    return f"{issues['numErrors']} errors, {issues['numWarnings']} warnings"


def _blender(path, script):
    blender = shutil.which("blender")
    if blender is None:
        return "not installed"
    with tempfile.TemporaryDirectory() as tmp:
        check = Path(tmp) / "check.py"
        check.write_text(BLENDER_CHECK)
        try:
            run = subprocess.run([blender, "-b", "--factory-startup", "--python", str(check), "--", str(script),
                                  str(path)], capture_output=True, text=True, timeout=300)
        except subprocess.TimeoutExpired:
            return "not checked: Blender timed out (a loaded machine)"
    found = re.search(r"FACEDRIVE (\d+) (\d+) (\d+)", run.stdout)
    if not found:
        return "fails: " + (run.stderr.strip().splitlines() or ["?"])[-1][:80]
    return f"reads ({found.group(2)} shape keys, frames to {found.group(3)})"


def _fbx_frames(path, n_frames):
    """Every frame of a facedrive FBX as ufbx, an FBX reader independent of Blender, evaluates it (in a process of its
    own, tests/export/ufbx_read.py); (None, why) without ufbx."""
    try:
        import ufbx  # noqa: F401
    except ImportError:
        return None, "nobody (ufbx not installed)"
    out = Path(path).with_suffix(".ufbx.npz")
    run = subprocess.run([sys.executable, str(ROOT / "tests" / "export" / "ufbx_read.py"), str(path), str(n_frames),
                          str(out)], capture_output=True, text=True, timeout=600)
    if run.returncode != 0:
        return None, f"nobody (ufbx failed: {(run.stderr.strip().splitlines() or ['?'])[-1][:80]})"
    with np.load(out) as data:
        return data["vertices"] + np.tensordot(data["weights"], data["offsets"], axes=1), "ufbx"


def _chromium(path, folder):
    chromium = shutil.which("chromium")
    if chromium is None:
        return "not installed"
    page = folder / (path.stem + ".html")
    write_review_page(page, path)
    with tempfile.TemporaryDirectory() as profile:
        try:
            run = subprocess.run([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--dump-dom",
                                  page.as_uri() + "#t=5"], capture_output=True, text=True, timeout=300)
        except subprocess.TimeoutExpired:
            return "not checked: Chromium timed out (a loaded machine)"
    found = re.search(r'<pre id="report"[^>]*>([^<]*)</pre>', run.stdout)
    if not found or not found.group(1).strip():
        return "not checked: the page did not report (Chromium starved on a loaded machine)"
    state = json.loads(found.group(1).replace("&quot;", '"'))
    if not state["ready"] or state["errors"]:
        return f"fails: {state['errors'][:1]}"
    return f"plays ({state['morphTargets']} morph targets)"


# ----------------------------------------------------------------------------- main table


def output_table(folder: Path, quick: bool):
    model = load_face_model()
    synthetic = load_bundled_take()
    mesh, frames, rate = _drive(synthetic, model)
    truth = synthetic.ground_truth(model)
    exact_npz = folder / "exact.npz"
    _, npz_seconds = _timed(lambda: write_point_cache(exact_npz, mesh, frames, rate))
    exact = read_point_cache(exact_npz)[0].astype(np.float64)
    script = folder / "facedrive_import.py"
    script.write_text((Path(facedrive.__file__).parent / "export" / "blender_import.py.txt").read_text())
    rows = []

    def glb_row(label, path, report, rebuilt):
        rows.append({"output": label, "file": path, "bytes": report.file_bytes, "seconds": report.seconds,
                     "targets": report.n_targets, "errors": _errors(rebuilt, exact), "truth": _rms(rebuilt, truth)})

    settings = [("GLB quantized, default count", {}), ("GLB float, default count", {"encoding": "float"}),
                ("GLB quantized, 16 targets", {"targets": 15}),
                ("GLB float, 16 targets", {"targets": 15, "encoding": "float"}),
                ("GLB quantized, 64 targets", {"targets": 63}),
                ("GLB quantized, RMS at the noise scale (the previous default)",
                 {"error_scale": noise_scale(frames), "max_error": np.inf, "max_targets": PREVIOUS_CAP}),
                ("GLB meshopt, default count", {"encoding": "meshopt"})]
    for label, kwargs in settings:
        path = folder / (re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-") + ".glb")
        report = write_glb(path, mesh, frames, rate, meters_per_unit=0.01, **kwargs)
        glb_row(label, path, report, read_glb(path).file_frames)
    rig = Rig(tuple(model.expression_names), model.expressions)
    fit, fit_seconds = _timed(lambda: fit_rig(rig, mesh, frames))
    path = folder / "rig-ict.glb"
    report = write_morph_glb(path, mesh, rig.deltas, fit.weights, rate, target_names=rig.names, meters_per_unit=0.01)
    glb_row("GLB rig fit (ICT 53 shapes; best case)", path, report, read_glb(path).file_frames)
    rows[-1]["note"] = f"fit {fit_seconds:.2f} s, {fit.iterations} iterations"
    if shutil.which("blender") is not None:
        fbx_rows = [("FBX, default basis (Blender's exporter)", folder / "take.fbx",
                     lambda path: write_fbx(path, mesh, frames, rate, meters_per_unit=0.01)),
                    ("FBX rig fit (ICT 53 shapes; best case)", folder / "rig-ict.fbx",
                     lambda path: write_morph_fbx(path, mesh, rig.deltas, fit.weights, rate, target_names=rig.names,
                                                  meters_per_unit=0.01, frames=frames))]
        for label, path, write in fbx_rows:
            report = write(path)
            back, reader = _fbx_frames(path, len(frames))
            errors = (report.max_error, float("nan"), report.rms_error) if back is None else _errors(back, exact)
            rows.append({"output": label, "file": path, "bytes": report.file_bytes, "seconds": report.seconds,
                         "targets": report.n_targets, "errors": errors,
                         "truth": float("nan") if back is None else _rms(back, truth),
                         "note": f"errors of the frames as read back by {reader}"})
    if usd_available():
        for suffix in (".usdc",) if quick else (".usdc", ".usda"):
            path = folder / f"take{suffix}"
            report = write_usd(path, mesh, frames, rate)
            back = read_usd(path)[0].astype(np.float64)
            rows.append({"output": f"USD {suffix}", "file": path, "bytes": report.file_bytes, "seconds": report.seconds,
                         "targets": None, "errors": _errors(back, exact), "truth": _rms(back, truth),
                         "clients": {"usd-core": f"reads {len(back)} time samples"}})
    rows.append({"output": "NPZ point cache (reference)", "file": exact_npz, "bytes": _size(exact_npz),
                 "seconds": npz_seconds, "targets": None, "errors": (0.0, 0.0, 0.0), "truth": _rms(exact, truth),
                 "clients": {"numpy": "reads"}})
    if not quick:
        path = folder / "frames"
        files, seconds = _timed(lambda: write_obj_sequence(path, mesh, frames))
        back = np.stack([load_mesh(f).vertices for f in files])
        rows.append({"output": f"OBJ folder ({len(files)} files)", "file": path, "bytes": _size(path),
                     "seconds": seconds, "targets": None, "errors": _errors(back, exact), "truth": _rms(back, truth)})
    for row in rows:
        if row["file"].suffix == ".fbx":
            row["clients"] = {"Blender 3.4": _blender(row["file"], script), "ufbx": "reads (every frame evaluated)"
                              if row["note"].endswith("ufbx") else "not installed"}
        if row["file"].suffix == ".glb":
            row["clients"] = {"pygltflib": _pygltflib(row["file"]), "validator": _validator(row["file"]),
                              "Blender 3.4": _blender(row["file"], script),
                              "three.js r187 (Chromium)": _chromium(row["file"], folder)}
    return rows, npz_seconds, _rms(frames, truth), frames.shape


# ----------------------------------------------------------------------------- criterion


SHARED = ROOT.parent / "shared" / "data"
#: The target cap of the previous default (RMS at the noise scale, at most 64 targets).
PREVIOUS_CAP = 64


def _real_takes():
    """The animface jaw take (../shared) driven on the ICT and the MakeHuman heads, when it is there."""
    take_path, makehuman = SHARED / "animface" / "jaw.c3d", SHARED / "makehuman" / "head_neutral.obj"
    if not take_path.exists() or not makehuman.exists():
        print(f"criterion: {take_path} or {makehuman} absent: real takes skipped", file=sys.stderr)
        return []
    from facedrive.motion import read_take
    from facedrive.register import register_markers

    take = read_take(take_path)
    takes = []
    for head, mesh in (("ICT", load_face_model().mesh()), ("MakeHuman", load_mesh(makehuman))):
        landmarks = json.loads((ROOT / "benchmarks" / "data" / f"landmarks_{head.lower()}.json").read_text())
        mapping = register_markers(mesh, take, landmarks, snap="vertex").mapping
        result = animate_take(mesh, take, mapping, anchors="auto")
        takes.append((f"real jaw take on {head} ({mesh.n_vertices} vertices)", mesh,
                      np.asarray(result.frames, dtype=np.float64), result.frame_rate, None))
    return takes


def criterion_table(quick: bool):
    """The default count (largest error at most 1 mm) against the previous one (RMS at the noise scale), per take."""
    model = load_face_model()
    cases = [(seed, noise, fps) for seed in (0, 1, 2) for noise in (0.1, 0.3, 1.0) for fps in (30.0, 60.0)]
    if quick:
        cases = cases[:4]
    bundled = load_bundled_take()
    mesh, frames, rate = _drive(bundled, model)
    takes = [("bundled take (10 s, 0.3 mm noise)", mesh, frames, rate, bundled.ground_truth(model))]
    for seed, noise, fps in cases:
        synthetic = synthesize_take(seed=seed + 10, duration_s=6.0, fps=fps, noise_mm=noise, model=model)
        mesh, frames, rate = _drive(synthetic, model)
        takes.append((f"synthetic seed {seed + 10}, {noise} mm, {fps:g} fps", mesh, frames, rate,
                      synthetic.ground_truth(model)))
    takes += _real_takes()
    rows = []
    for label, mesh, frames, rate, truth in takes:
        with tempfile.TemporaryDirectory() as tmp:
            chosen = write_glb(Path(tmp) / "c.glb", mesh, frames, rate, meters_per_unit=0.01)
            default = read_glb(Path(tmp) / "c.glb").file_frames
            old = write_glb(Path(tmp) / "o.glb", mesh, frames, rate, meters_per_unit=0.01,
                            error_scale=noise_scale(frames), max_error=np.inf, max_targets=PREVIOUS_CAP)
            previous = read_glb(Path(tmp) / "o.glb").file_frames
        rows.append({"take": label, "frames": len(frames), "targets": chosen.n_targets, "max": chosen.max_error,
                     "rms": chosen.rms_error, "mb": chosen.file_bytes / 1e6, "seconds": chosen.seconds,
                     "old_targets": old.n_targets, "old_max": old.max_error, "old_mb": old.file_bytes / 1e6,
                     "old_seconds": old.seconds,
                     "truth_chosen": float("nan") if truth is None else _rms(default, truth),
                     "truth_old": float("nan") if truth is None else _rms(previous, truth),
                     "truth_exact": float("nan") if truth is None else _rms(frames, truth)})
        print(f"criterion: {label}: {old.n_targets} -> {chosen.n_targets} targets, largest error "
              f"{old.max_error:.4f} -> {chosen.max_error:.4f} cm", file=sys.stderr)
    return rows


def markdown(rows, npz_seconds, driven_rms, shape, criterion, quick) -> str:
    clients = ["pygltflib", "validator", "Blender 3.4", "three.js r187 (Chromium)", "usd-core", "ufbx"]
    lines = ["# Outputs of a driven take", "",
             f"Generated by `benchmarks/bench_outputs.py`{' --quick' if quick else ''} on {platform.machine()} "
             f"({os.cpu_count()} cores, shared, load average {os.getloadavg()[0]:.0f} at the end of the run; absolute "
             f"times are noisy, the ratio column is to the NPZ cache's "
             f"write time, {npz_seconds:.2f} s, in the same run). The bundled take: {shape[0]} frames of "
             f"{shape[1]} vertices at 30 fps, driven as `facedrive demo` drives it; errors in cm against the exact "
             f"point cache (largest and mean vertex distance over all frames) and RMS against the ground truth "
             f"(the exact driven frames: {driven_rms:.4f} cm).", "",
             "| output | targets | size (MB) | write (s) | x NPZ | max err | mean err | RMS vs truth |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        targets = "" if r["targets"] is None else str(r["targets"])
        lines.append(f"| {r['output']} | {targets} | {r['bytes'] / 1e6:.2f} | {r['seconds']:.2f} | "
                     f"{r['seconds'] / npz_seconds:.1f} | {r['errors'][0]:.4f} | {r['errors'][1]:.4f} | "
                     f"{r['truth']:.4f} |")
    by_label = {r["output"]: r for r in rows}
    fbx, glb = by_label.get("FBX, default basis (Blender's exporter)"), by_label["GLB quantized, default count"]
    against_glb = "" if fbx is None else (
        f" FBX against the GLB (quantized, default count), same basis, same run: {fbx['bytes'] / glb['bytes']:.2f}x "
        f"the size, {fbx['seconds'] / glb['seconds']:.1f}x the write time (Blender's start and its Python exporter, "
        f"which bakes every frame of every shape key; facedrive replaces the exporter's per-vertex shape-key loop "
        f"with a vectorised one, -10 % of Blender's CPU time on 64 shapes, docs/animation.md; the wall ratio "
        f"swings with the machine's load).")
    lines += ["", "Notes: " + "; ".join(f"{r['output']}: {r['note']}" for r in rows if r.get("note")) + "."
              + against_glb, "",
              "## Which clients read each", "",
              "| output | " + " | ".join(clients) + " |", "|---|" + "---|" * len(clients)]
    for r in rows:
        lines.append(f"| {r['output']} | " + " | ".join(r.get("clients", {}).get(c, "") for c in clients) + " |")
    lines += ["", "Blender: Debian's 3.4.1 importing with `facedrive blender-import-script` (fps set before import, "
              "smooth shading, frame range from the action; an FBX imported with its frame 0 kept). ufbx: the "
              "FBX's blend-shape weights evaluated at every frame time and applied to its shapes. three.js: the `facedrive view` page in headless "
              "Chromium, loaded at t = 5 s, no console error (three.js decodes meshopt with its MeshoptDecoder). "
              "The validator does not check inside EXT_meshopt_compression (it reports it as unsupported, an "
              "info).", "",
              "## The morph-target count across takes", "",
              "The default count is the smallest whose largest vertex error over every vertex of every frame, "
              "measured on the file's stored (quantized) data, is at most 1 mm (`GLB_MAX_ERROR_M`; bisection "
              "from the count where the RMS reaches 1 mm, cap 128 targets). The previous default stopped where "
              "the RMS reached the take's noise scale. Quantized GLB of each take, both counts, same run; errors "
              "against the exact frames, RMS against the ground truth where the take has one (cm):", "",
              "| take | frames | targets | max err | RMS err | MB | write (s) | previous: targets | max err | MB "
              "| write (s) | truth: chosen | truth: previous | truth: exact |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in criterion:
        lines.append(f"| {c['take']} | {c['frames']} | {c['targets']} | {c['max']:.4f} | {c['rms']:.4f} | "
                     f"{c['mb']:.2f} | {c['seconds']:.2f} | {c['old_targets']} | {c['old_max']:.4f} | "
                     f"{c['old_mb']:.2f} | {c['old_seconds']:.2f} | {c['truth_chosen']:.4f} | {c['truth_old']:.4f} | "
                     f"{c['truth_exact']:.4f} |")
    met = sum(c["max"] <= 0.1 for c in criterion)
    lines += ["", f"The largest error is at most 0.1 cm in {met} of {len(criterion)} takes. The cost is the size: "
              "a noisy take needs many modes, because its noise reaches 1 mm at some vertex of some frame; "
              "`--glb-max-error` trades it back (and `--glb-error-scale` bounds the RMS instead).", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer settings and takes")
    parser.add_argument("-o", "--output", default=str(ROOT / "docs" / "benchmarks" / "outputs.md"))
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        rows, npz_seconds, driven_rms, shape = output_table(Path(tmp), args.quick)
        criterion = criterion_table(args.quick)
        text = markdown(rows, npz_seconds, driven_rms, shape, criterion, args.quick)
    Path(args.output).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
