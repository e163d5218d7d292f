"""Preview benchmark (issue 21): MP4 and GIF previews of a whole take, against matplotlib's renderer.

A 1,500-frame take (50 s at 30 frames/s, synthesised and driven on the 11,248-vertex ICT
head by ``animate_take``, float32 frames) is saved once; then each measurement runs in a fresh
child process that loads it, so its peak resident memory (``ru_maxrss``) is its own:

- ``facedrive.export.preview_mp4`` (numpy scan-line rasteriser, frames streamed to ffmpeg);
- ``preview_gif`` with its default bound of images;
- the previous renderer (one matplotlib ``PolyCollection`` per frame on an Agg canvas, every
  image held until the encoder starts), on the first ``--old-frames`` frames only: at about
  70 ms a frame the whole take would take minutes. Its per-frame time is compared with the
  new renderer's on the same frames, in the same run.

- with ``--baseline COMMIT``, the same MP4 and GIF with facedrive as it was at that commit (its
  ``src/facedrive`` unpacked by ``git archive`` and run in the same kind of child): before and
  after, in the same run.

Each child reports its own wall and CPU seconds and peak memory, and ffmpeg's (the encoder runs
as a child process: its CPU seconds and peak resident set come from ``RUSAGE_CHILDREN``).

Targets: the MP4 of 1,500 frames in at most 20 s and 500 MB peak.

    python benchmarks/bench_previews.py [--frames 1500] [--old-frames 150] [--baseline COMMIT]
        [--markdown docs/benchmarks/previews.md]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SIZE_MP4 = (480, 544)  # preview_mp4's default
SIZE_GIF = (320, 360)  # preview_gif's default


def _peak_mb() -> float:
    """This process's peak resident memory. VmHWM, not ru_maxrss: Linux carries ru_maxrss over from the parent
    (its size when it forked this child), VmHWM starts afresh with the program."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024  # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: kilobytes


def _make_take(path: Path, n_frames: int) -> dict:
    from facedrive.animate import animate_take
    from facedrive.datasets import load_face_model
    from facedrive.motion import synthesize_take

    model = load_face_model()
    synthetic = synthesize_take(seed=5, duration_s=n_frames / 30.0, fps=30.0, n_markers=100)
    mesh = model.mesh(synthetic.target_neutral(model))
    neutral = f"{synthetic.neutral_frames.start}:{synthetic.neutral_frames.stop}"
    result = animate_take(mesh, synthetic.take, synthetic.marker_map, neutral_frames=neutral)
    frames = np.ascontiguousarray(result.frames)  # (F, N, 3) float32, as animate returns them
    np.save(path.with_suffix(".npy"), frames)  # memory-mapped by the children: no second copy while loading
    np.savez(path, faces=mesh.faces, rate=result.frame_rate)
    return {"frames": int(len(frames)), "vertices": int(frames.shape[1]), "dtype": str(frames.dtype),
            "frame_rate": float(result.frame_rate)}


def _old_images(frames, triangles, view, size):
    """The renderer previews used before: matplotlib, one frame at a time, every image kept."""
    from facedrive.export.render import _SKIN, _camera, _draw, _facecolors, _limits, _scene, _style, new_figure

    width, height = size
    camera = _camera(view)
    limits = _limits([(f @ camera.T)[:, :2] for f in frames[:: max(1, len(frames) // 50)]], margin=0.08)
    figure = new_figure(width / 100.0, height / 100.0, 100.0)
    ax = figure.add_axes((0, 0, 1, 1))
    _style(ax, limits)
    images = np.empty((len(frames), height, width, 3), dtype=np.uint8)
    for i, vertices in enumerate(frames):
        for collection in list(ax.collections):
            collection.remove()
        scene = _scene(np.asarray(vertices, np.float64), triangles, camera)
        _draw(ax, scene, _facecolors(scene, triangles, None, None, None, _SKIN))
        figure.canvas.draw()
        images[i] = np.asarray(figure.canvas.buffer_rgba())[:height, :width, :3]
    return images


def _child(kind: str, take: str, out: str, n_old: int) -> dict:
    from facedrive.export import preview_gif, preview_mp4
    from facedrive.export.raster import preview_images
    from facedrive.mesh import Mesh

    data = np.load(take)
    faces, rate = data["faces"], float(data["rate"])
    frames = np.load(Path(take).with_suffix(".npy"), mmap_mode="r")  # pages count in the peak as they are read
    before = _peak_mb()
    t0, c0 = time.perf_counter(), time.process_time()
    result: dict = {"kind": kind}
    if kind == "mp4":
        preview_mp4(out, frames, faces, rate)
        result["frames"] = len(frames)
    elif kind == "gif":
        from facedrive.export.preview import gif_delays

        preview_gif(out, frames, faces, rate)
        stride, delays = gif_delays(len(frames), rate)
        result.update(frames=len(frames), images=len(delays), stride=int(stride), images_per_second=rate / stride,
                      duration_s=float(delays.sum()) / 100)
    elif kind in ("old-render", "new-render"):
        triangles = Mesh(frames[0].astype(np.float64), faces).triangles()
        subset = frames[:n_old]
        if kind == "old-render":
            _old_images(subset, triangles, "front", SIZE_MP4)
        else:
            for _ in preview_images(subset, triangles, "front", SIZE_MP4):
                pass
        result["frames"] = len(subset)
    t1, c1 = time.perf_counter(), time.process_time()
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    # the encoder's CPU seconds; not its peak: RUSAGE_CHILDREN's ru_maxrss counts the forked copy of this process
    result.update(wall_s=t1 - t0, cpu_s=c1 - c0, peak_mb=_peak_mb(), before_mb=before,
                  encoder_cpu_s=children.ru_utime + children.ru_stime)
    if kind in ("mp4", "gif"):
        result["file_mb"] = os.path.getsize(out) / 1e6
    return result


def _run(kind: str, take: Path, folder: Path, n_old: int, baseline: Path | None = None) -> dict:
    """One measurement in a fresh child; ``kind`` ending in ``-before`` runs the baseline's facedrive."""
    plain = kind.removesuffix("-before")
    out = folder / f"preview.{'gif' if plain == 'gif' else 'mp4'}"
    env = dict(os.environ)
    if plain != kind:  # the child reports the plain kind; the caller files it under ``kind``
        env["PYTHONPATH"] = str(baseline) + os.pathsep + env.get("PYTHONPATH", "")
    done = subprocess.run([sys.executable, __file__, "--child", plain, str(take), str(out), str(n_old)],
                          capture_output=True, text=True, env=env)
    for line in done.stdout.splitlines():
        if line.startswith("RESULT "):
            return {**json.loads(line[len("RESULT "):]), "kind": kind}
    return {"kind": kind, "error": (done.stderr.strip().splitlines() or ["no output"])[-1]}


def _unpack(commit: str, folder: Path) -> Path:
    """``src/facedrive`` as it was at ``commit``, unpacked under ``folder``; the folder to put on PYTHONPATH."""
    root = Path(__file__).resolve().parents[1]
    archive = subprocess.run(["git", "-C", str(root), "archive", commit, "src/facedrive"], capture_output=True,
                             check=True).stdout
    folder.mkdir(parents=True, exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder / "src"


def _row(label: str, r: dict, target: bool) -> str:
    met = "met" if r["wall_s"] <= 20 and r["peak_mb"] <= 500 else "MISSED"
    return (f"| {label} | {r['wall_s']:.1f} s | {r['cpu_s']:.1f} + {r['encoder_cpu_s']:.1f} CPU-s | "
            f"{r['peak_mb']:.0f} MB ({r['before_mb']:.0f} MB before it started) "
            f"| {r['file_mb']:.1f} MB | {'<= 20 s, <= 500 MB: ' + met if target else ''} |")


def report(take: dict, runs: dict, repeats: int) -> str:
    mp4, gif, old, new = runs["mp4"], runs["gif"], runs["old-render"], runs["new-render"]
    per_old, per_new = old["wall_s"] / old["frames"], new["wall_s"] / new["frames"]
    shown = "every frame" if gif["stride"] == 1 else f"one frame in {gif['stride']}"
    lines = ["# Preview benchmark (issue 21)", "",
             "Generated by `python benchmarks/bench_previews.py`. Machine: 2 cores, shared with other jobs "
             f"(load average {os.getloadavg()[0]:.1f} at the end), so wall seconds are upper bounds; each "
             f"measurement is a fresh child process, the fastest of {repeats}; peak memory is the child's whole "
             "resident set (`VmHWM`: Python, numpy, matplotlib, the take's frames as they are read); the encoder "
             "(ffmpeg, a child process: x264 preset `veryfast`, CRF 15, yuv420p, raw RGB frames through a pipe) is "
             "shown beside, its CPU seconds from `RUSAGE_CHILDREN` (its own peak memory is not measured). The target counts wall time; on a "
             "shared machine the CPU seconds are the steadier figure.", "",
             f"Take: {take['frames']:,} frames at {take['frame_rate']:.0f} frames/s on the {take['vertices']:,}-vertex "
             f"ICT head ({take['dtype']}, {take['frames'] * take['vertices'] * 12 / 1e6:.0f} MB of frames).", "",
             "| output | wall | CPU (ours + encoder) | peak memory | file | target |", "|---|---|---|---|---|---|",
             _row(f"MP4, every frame, {SIZE_MP4[0]} x {SIZE_MP4[1]}", mp4, True),
             *([_row("MP4, the baseline's", runs["mp4-before"], True)] if "mp4-before" in runs else []),
             _row(f"GIF, {gif['images']} images ({shown}, {gif['images_per_second']:.0f} images/s for "
                  f"{gif['duration_s']:.1f} s, the take's duration), {SIZE_GIF[0]} x {SIZE_GIF[1]}", gif, False),
             *([_row("GIF, the baseline's", runs["gif-before"], False)] if "gif-before" in runs else []), "",
             f"Renderer alone on the first {new['frames']} frames at {SIZE_MP4[0]} x {SIZE_MP4[1]}, same run: numpy "
             f"scan-line rasteriser {1e3 * per_new:.1f} ms a frame, the previous matplotlib renderer "
             f"{1e3 * per_old:.1f} ms a frame (**{per_old / per_new:.1f}x**); the previous renderer would take about "
             f"{per_old * take['frames']:.0f} s to draw the whole take, before encoding, and holds every image "
             f"({take['frames'] * SIZE_MP4[0] * SIZE_MP4[1] * 3 / 1e6:.0f} MB at this size)."]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=1500)
    ap.add_argument("--old-frames", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--markdown", type=Path)
    ap.add_argument("--baseline", metavar="COMMIT", help="also measure MP4 and GIF with facedrive at COMMIT")
    ap.add_argument("--kinds", nargs="+", default=["old-render", "new-render", "mp4", "gif"],
                    help="measurements to run (the report needs all four)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        take_path = folder / "take.npz"
        take = _make_take(take_path, args.frames)
        print(f"take {take}", file=sys.stderr, flush=True)
        baseline = None if args.baseline is None else _unpack(args.baseline, folder / "baseline")
        kinds = list(args.kinds)
        if baseline is not None:
            kinds[kinds.index("mp4"):kinds.index("mp4")] = ["mp4-before"]
            kinds += ["gif-before"]
        runs: dict = {}
        for _ in range(args.repeats):
            for kind in kinds:
                r = _run(kind, take_path, folder, args.old_frames, baseline)
                print(r, file=sys.stderr, flush=True)
                if "error" in r:
                    raise SystemExit(f"{kind}: {r['error']}")
                if kind not in runs or r["wall_s"] < runs[kind]["wall_s"]:
                    runs[kind] = r
    print(json.dumps(runs), file=sys.stderr)
    if not {"old-render", "new-render", "mp4", "gif"} <= set(runs):
        return
    text = report(take, runs, args.repeats)
    print(text)
    if args.markdown:
        args.markdown.write_text(text)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        print("RESULT " + json.dumps(_child(sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]))))
    else:
        main()
