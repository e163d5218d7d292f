"""``facedrive demo``: the main job on bundled data, then every method compared on one frame.

It needs nothing outside the package: the ICT skin subset and a synthetic take ship in
``facedrive/data``.

1. A performance (``animation/``): the bundled 10 s mocap take of one ICT identity (the
   actor, with head motion, marker noise and dropouts) is stabilised, retargeted onto a
   different identity's neutral head, and drives it to ``animation.glb`` and a preview
   ``animation.gif``; the per-frame RMS against the ground truth (the same expression
   weights on the driven identity) is printed, mean and maximum.
2. One frame, every method (``compare/``): a seeded pair (a random person, neutral and with
   a mix of expressions) gives the motion data, the target's positions at the 68 Multi-PIE
   landmarks plus 200 random vertices. Each driver moves the neutral source there; the
   result is compared with the whole target: ``source.obj``, ``truth.obj``,
   ``result_<method>.obj``, ``markers.json``, ``comparison.png`` (renders and error heat
   maps), ``summary.md`` and ``summary.json``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from .datasets import load_face_model, sample_pair, static_vertices
from .drivers import driver_names, make_driver
from .errors import FaceDriveError
from .files import atomic_write, confined_output
from .mesh import save_mesh
from .solve import rms

N_RANDOM_MARKERS = 200


def demo_markers(model, seed: int) -> np.ndarray:
    """The 68 landmarks plus 200 other skin vertices drawn with ``seed``."""
    rng = np.random.default_rng(seed)
    rest = np.setdiff1d(np.arange(model.n_vertices), model.landmarks)
    return np.concatenate([model.landmarks, rng.choice(rest, N_RANDOM_MARKERS, replace=False)])


def compare_methods(out_dir: Path, seed: int = 0, methods: list[str] | None = None) -> list[dict]:
    """Drive one bundled pair with every method and write meshes and a summary to ``out_dir``."""
    model = load_face_model()
    pair = sample_pair(model, seed)
    markers = demo_markers(model, seed)
    source = model.mesh(pair.source)
    save_mesh(_inside(out_dir, "source.obj"), source)
    save_mesh(_inside(out_dir, "truth.obj"), source, pair.target)
    names = methods or driver_names()
    rows = []
    for name in names:
        t0 = time.perf_counter()
        drv = make_driver(name, source, markers)
        t1 = time.perf_counter()
        result = drv.drive(pair.target[markers])
        t2 = time.perf_counter()
        err = np.linalg.norm(result - pair.target, axis=1)
        save_mesh(_inside(out_dir, f"result_{name}.obj"), source, result)
        rows.append({"method": name, "rms": rms(result, pair.target), "max": float(err.max()),
                     "setup_s": t1 - t0, "frame_ms": 1e3 * (t2 - t1)})
        print(f"  {name:12s} rms {rows[-1]['rms']:.4f} cm", file=sys.stderr)
    expr = {model.expression_names[i]: round(float(w), 3) for i, w in enumerate(pair.expression_weights) if w > 0}
    info = {"seed": seed, "n_vertices": model.n_vertices, "n_markers": int(len(markers)), "expression": expr,
            "rms_no_driving": rms(pair.source, pair.target), "methods": rows}
    atomic_write(_inside(out_dir, "markers.json"), lambda p: p.write_text(json.dumps([int(i) for i in markers])))
    atomic_write(_inside(out_dir, "summary.json"), lambda p: p.write_text(json.dumps(info, indent=1)))
    atomic_write(_inside(out_dir, "summary.md"), lambda p: p.write_text(_summary_markdown(info)))
    return rows


def _summary_markdown(info: dict) -> str:
    lines = [f"# facedrive demo (seed {info['seed']})", "",
             f"Bundled ICT skin ({info['n_vertices']} vertices), {info['n_markers']} feature vertices; "
             f"expression: {', '.join(f'{k} {v}' for k, v in info['expression'].items())}. "
             f"RMS of the undriven source against the truth: {info['rms_no_driving']:.4f} cm.", "",
             "| method | RMS (cm) | max error (cm) | set-up (s) | one frame (ms) |", "|---|---|---|---|---|"]
    for r in sorted(info["methods"], key=lambda r: r["rms"]):
        lines.append(f"| {r['method']} | {r['rms']:.4f} | {r['max']:.4f} | {r['setup_s']:.3f} | {r['frame_ms']:.2f} |")
    return "\n".join(lines) + "\n"


def render_comparison_picture(out_dir: Path, seed: int, methods: list[str]) -> Path:
    """Source | each method | truth, with per-vertex error heat maps, front and side."""
    from .export import render_comparison

    model = load_face_model()
    pair = sample_pair(model, seed)
    from .mesh import load_mesh

    meshes = {"source": pair.source}
    errors = {}
    for name in methods:
        result = load_mesh(_inside(out_dir, f"result_{name}.obj")).vertices
        meshes[name] = result
        errors[name] = np.linalg.norm(result - pair.target, axis=1)
    meshes["truth"] = pair.target
    path = _inside(out_dir, "comparison.png")
    render_comparison(path, meshes, model.faces, errors, views=("front", "side"), units="cm",
                      title=f"demo pair {seed}: per-vertex error against the truth")
    return path


def animation_demo(out_dir: Path, *, preview: bool = True, progress=None) -> dict:
    """Drive the bundled take onto another identity: GLB, GIF and per-frame RMS."""
    from .animate import animate_take
    from .export import preview_gif, write_glb
    from .motion import load_bundled_take

    synthetic = load_bundled_take()
    model = load_face_model()
    mesh = model.mesh(synthetic.target_neutral(model))
    neutral = synthetic.neutral_frames
    # the take has no markers on the back of the head and neck: hold a few static vertices there
    anchors = static_vertices(model, exclude=list(synthetic.marker_map.values()))
    result = animate_take(mesh, synthetic.take, synthetic.marker_map, anchors=anchors,
                          neutral_frames=slice(neutral.start, neutral.stop), progress=progress)
    truth = synthetic.ground_truth(model)
    per_frame = np.sqrt(((result.frames - truth) ** 2).sum(axis=2).mean(axis=1))
    undriven = np.sqrt(((mesh.vertices[None] - truth) ** 2).sum(axis=2).mean(axis=1))
    save_mesh(_inside(out_dir, "neutral.obj"), mesh)
    glb = write_glb(_inside(out_dir, "animation.glb"), mesh, result.frames, result.frame_rate, meters_per_unit=0.01)
    if preview:
        preview_gif(_inside(out_dir, "animation.gif"), result.frames, mesh.triangles(), result.frame_rate)
    info = {"frames": int(result.frames.shape[0]), "frame_rate": result.frame_rate,
            "markers": int(len(result.markers)), "missing_fraction": float(np.isnan(synthetic.take.positions).mean()),
            "rms_mean": float(per_frame.mean()), "rms_max": float(per_frame.max()),
            "rms_undriven_mean": float(undriven.mean()), "anchors": int(len(anchors)), "setup_s": result.timings["setup"],
            "frames_per_second": result.timings["frames_per_second"], "glb_targets": glb.n_targets,
            "glb_max_error": glb.max_error, "held_frames": int(len(result.held_frames))}
    atomic_write(_inside(out_dir, "rms_per_frame.csv"),
                 lambda p: p.write_text("frame,rms_cm\n" + "".join(f"{i},{e:.6f}\n" for i, e in enumerate(per_frame))))
    atomic_write(_inside(out_dir, "summary.json"), lambda p: p.write_text(json.dumps(info, indent=1)))
    return info


def run_demo(out_dir: Path, seed: int = 0) -> int:
    """The CLI's ``demo`` command; returns the exit code."""
    from .progress import stderr_progress

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise FaceDriveError(f"-o {out_dir}: exists and is not a folder")
    (_inside(out_dir, "animation")).mkdir(parents=True, exist_ok=True)
    (_inside(out_dir, "compare")).mkdir(parents=True, exist_ok=True)
    print(f"facedrive demo: the bundled take drives another ICT identity, into {out_dir / 'animation'}", file=sys.stderr)
    with stderr_progress("driving the take") as bar:
        task = bar.add_task("drive", total=1)
        anim = animation_demo(_inside(out_dir, "animation"),
                              progress=lambda done, total: bar.update(task, completed=done, total=total))
    print(f"animation: {anim['frames']} frames at {anim['frame_rate']:g} fps, {anim['markers']} markers "
          f"({100 * anim['missing_fraction']:.1f}% of samples missing), stabilised and retargeted; "
          f"{anim['anchors']} static vertices on the back of the head held as anchors")
    print(f"  RMS against the ground truth per frame: mean {anim['rms_mean']:.4f} cm, max {anim['rms_max']:.4f} cm "
          f"(undriven neutral: mean {anim['rms_undriven_mean']:.4f} cm)")
    print(f"  set-up {anim['setup_s']:.2f} s, {anim['frames_per_second']:.0f} frames/s; GLB with {anim['glb_targets']} "
          f"morph targets (largest reconstruction error {anim['glb_max_error']:.3f} cm)")
    print(f"  wrote {out_dir / 'animation' / 'animation.glb'} and {out_dir / 'animation' / 'animation.gif'}")
    print(f"facedrive demo: one frame (seed {seed}), every method, into {out_dir / 'compare'}", file=sys.stderr)
    rows = compare_methods(_inside(out_dir, "compare"), seed)
    render_comparison_picture(_inside(out_dir, "compare"), seed, [r["method"] for r in rows])
    print((_inside(out_dir, "compare") / "summary.md").read_text())
    print(f"  wrote {out_dir / 'compare' / 'comparison.png'}")
    return 0


def _inside(out_dir: Path, name: str) -> Path:
    """A file of the demo's folder; a symlink planted at its name (or on the way) is refused, not written through."""
    confined_output(out_dir, name, what=f"-o {out_dir}:")
    return out_dir / name
