"""Streaming memory (issue 17): does peak memory grow with a streamed take's length beyond the take itself?

Streams a short and a long take of the same markers to ``.raw`` with ``facedrive animate``,
each in its own process, and reads that process's peak resident set (``os.wait4``'s
``ru_maxrss``). The growth per frame, ``(peak_long - peak_short) / (F_long - F_short)``,
is compared with the take's own float64 bytes per frame (``m x 3 x 8``): the README
promises that a streamed take's memory does not grow with its length beyond the take.

The take: the bundled synthetic take's first ``--markers`` markers (default 41, the size
of a real jaw take), its 300 frames repeated (neutral frames 0:30), on the bundled
11,248-vertex ICT surface. The output (``F x N x 3`` float32) is written to a temporary
folder and deleted.

    python benchmarks/bench_stream_memory.py [--short 20000] [--long 100000] [--markers 41]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import facedrive as fd
from facedrive.datasets import load_face_model
from facedrive.motion import Take, load_bundled_take, write_take


def prepare(folder: Path, n_markers: int) -> tuple[Path, Path, object]:
    synthetic = load_bundled_take()
    mesh = load_face_model().mesh(synthetic.target_neutral())
    mesh_path = folder / "head.obj"
    fd.save_mesh(mesh_path, mesh)
    names = synthetic.take.marker_names[:n_markers]
    map_path = folder / "map.json"
    map_path.write_text(json.dumps({n: int(synthetic.marker_map[n]) for n in names}))
    return mesh_path, map_path, synthetic.take.select(markers=names)


def peak_rss_mib(command: list[str]) -> float:
    """Peak resident set of one child process, MiB (ru_maxrss is KiB on Linux)."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    with tempfile.TemporaryFile() as log:  # a file, not a pipe: a full pipe would block the child
        child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=log, env=env)
        _, status, usage = os.wait4(child.pid, 0)
        log.seek(0)
        if status != 0:
            raise SystemExit(f"{' '.join(command)} failed:\n{log.read().decode()}")
    return usage.ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", type=int, default=20_000)
    parser.add_argument("--long", type=int, default=100_000)
    parser.add_argument("--markers", type=int, default=41)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        mesh_path, map_path, base = prepare(folder, args.markers)
        peaks = {}
        for n_frames in (args.short, args.long):
            repeats = -(-n_frames // base.n_frames)
            take = Take(np.tile(base.positions, (repeats, 1, 1))[:n_frames], base.marker_names,
                        frame_rate=base.frame_rate, units=base.units, up_axis=base.up_axis)
            take_path = folder / f"take_{n_frames}.npz"
            write_take(take_path, take)
            out = folder / f"out_{n_frames}.raw"
            peaks[n_frames] = peak_rss_mib([sys.executable, "-m", "facedrive.cli", "animate", str(mesh_path),
                                            str(take_path), "--map", str(map_path), "--neutral-frames", "0:30",
                                            "-o", str(out), "--quiet"])
            out.unlink()
            take_path.unlink()
            print(f"{n_frames:>7} frames x {args.markers} markers: peak RSS {peaks[n_frames]:7.1f} MiB", flush=True)
    take_bytes = args.markers * 3 * 8
    growth = (peaks[args.long] - peaks[args.short]) * 2**20 / (args.long - args.short)
    print(f"growth: {growth:.0f} bytes/frame = {growth / take_bytes:.2f} x the take's own float64 "
          f"{take_bytes} bytes/frame; peak ratio long/short {peaks[args.long] / peaks[args.short]:.2f}")


if __name__ == "__main__":
    main()
