"""Cleaning takes: injected corruption found and repaired, gap fills compared, and the timings.

Real takes have no ground-truth corruption, so it is made: a seeded generator corrupts a
take with

* swaps of a marker and its nearest mapped neighbour for 10-90 frames;
* spikes of 5-20 mm (a random direction per frame) over 1-3 frames;
* gaps of 0.5-2 s;
* slips of 4-8 mm from a frame to the end of the take (constant in the head's frame);
* trajectories cut for 0.5-2 s and continued under an unlabelled name (``*<k>``),

each on its own marker and frames (with a margin), never on the stable markers (the head's
stabilisation rests on them and cleaning does not redo it: docs/cleaning.md): 8 events of one kind per copy of the
take, and then 8 of every kind in one copy; :func:`facedrive.clean.clean_take` cleans each. Per kind: detection precision and recall (an event found counts when its kind,
its marker(s) and its frames match an injected one), RMS of the repaired samples against
the original take (mm), and the change to every sample that was not corrupted (median,
99th percentile, mm). Gap fills (a take with gaps only) are compared by gap length: linear,
cubic spline on the marker's own samples, rigid-neighbour ("relational") fill, the bare
prediction (what the driver's missing-marker solve puts there today) and the cleaning's
fill. Timings: ``animate_take``, ``leave_one_out`` (``facedrive evaluate``'s work) and
``clean_take`` on the same take and map, the fastest of 3 each, in the same process
(ratios; the machine is shared, absolute seconds are noisy).

Takes: the bundled synthetic take, and the real animface jaw take (../shared) on the ICT
head and on the MakeHuman head with the maps benchmarks/bench_real_captures.py builds
(``register_markers`` from benchmarks/data/landmarks_<head>.json).

    nice -n 10 python benchmarks/bench_cleaning.py [--cases bundled,jaw-ict,jaw-makehuman] [--seed 0] [--per-kind 8]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from timing import best_time  # noqa: E402
# ../shared next to the checkout (or next to the folder of worktrees it sits in)
SHARED = ROOT.parent / "shared" / "data"
JAW = SHARED / "animface" / "jaw.c3d"
MAKEHUMAN = SHARED / "makehuman" / "head_neutral.obj"
KINDS = ("swap", "spike", "slip", "gap", "relabelled")
MARGIN = 15  # frames kept free around each injected event


def load_case(name: str):
    """(mesh, take, marker map, animate options) of a named case."""
    from facedrive.datasets import load_face_model
    from facedrive.mesh import load_mesh
    from facedrive.motion import load_bundled_take, read_take
    from facedrive.register import register_markers

    if name == "bundled":
        synthetic = load_bundled_take()
        return load_face_model().mesh(synthetic.target_neutral()), synthetic.take, synthetic.marker_map, {}
    head = name.split("-", 1)[1]
    if not JAW.exists() or (head == "makehuman" and not MAKEHUMAN.exists()):
        return None
    mesh = load_face_model().mesh() if head == "ict" else load_mesh(MAKEHUMAN)
    take = read_take(JAW)
    landmarks = json.loads((ROOT / "benchmarks" / "data" / f"landmarks_{head}.json").read_text())
    return mesh, take, register_markers(mesh, take, landmarks).mapping, {}


def fixed_choices(mesh, take, mapping):
    """The automatic neutral frames and stable markers of the uncorrupted take, to clean its corrupted copies with.

    Corruption may move the automatic choices (a gap over the whole neutral window stops the
    take); the neutral window is also kept free of injected events.
    """
    from facedrive.animate import TakePreparation, prepare_take
    from facedrive.motion import resolve_marker_map, stabilise
    from facedrive.motion.auto import choose_neutral_frames

    preparation = TakePreparation()
    prepared = prepare_take(mesh, take, mapping, preparation)
    columns, _ = resolve_marker_map(take, mapping, mesh)
    # the stabilisation animate did (the prepared take keeps its head poses, not its positions)
    converted = take.to_units(preparation.mesh_units).to_up_axis(preparation.mesh_up_axis)
    stabilised = stabilise(converted, stable_markers=list(prepared.stabilisation.stable_markers)).positions[:, columns]
    neutral = choose_neutral_frames(stabilised, take.frame_rate).frames
    return {"neutral_frames": f"{neutral.start}:{neutral.stop}",
            "stable_markers": list(prepared.stabilisation.stable_markers)}, neutral


def _head_rotations(mesh, take, mapping, options):
    """Per-frame rotations taking an offset in the head's frame to the take's frame (take units and axes)."""
    from facedrive.animate import prepare_take, split_options
    from facedrive.motion import Take

    prepared = prepare_take(mesh, take, mapping, split_options(options)[0])
    eye = Take(np.eye(3)[None], ["x", "y", "z"], take.frame_rate, units=take.units, up_axis=take.up_axis)
    C = eye.to_units(options.get("mesh_units", "cm")).to_up_axis(options.get("mesh_up_axis", "y")).positions[0].T
    C = C / np.cbrt(np.linalg.det(C))  # the axes' rotation only
    R = prepared.stabilisation.rotations
    R = np.where(np.isfinite(R), R, np.eye(3))
    return np.einsum("ij,fjk,kl->fil", C.T, R, C)


def inject(take, mapping, mesh, rotations, rng, per_kind: int, kinds=KINDS, keep_free=slice(0, 0), spare=()):
    """A corrupted copy of ``take`` and the injected events; positions stay in the take's units."""
    from facedrive.motion import Take, resolve_marker_map
    from facedrive.motion.io import UNITS

    columns, _ = resolve_marker_map(take, mapping, mesh)
    n = take.n_frames
    mm = UNITS["mm"] / UNITS[take.units]  # take units per mm
    original = take.positions
    dirty = original.copy()
    extra, extra_names, events = [], [], []
    busy = np.zeros((n, take.n_markers), dtype=bool)
    busy[keep_free] = True
    neutral = np.zeros(n, dtype=bool)
    neutral[keep_free] = True
    rest = np.nanmedian(original, axis=0)
    # the stable markers are spared: the head's stabilisation rests on them, and cleaning does not redo it
    mapped = np.asarray([c for c in columns if take.marker_names[c] not in set(spare)])
    rate = take.frame_rate

    def free(cols, a, b, across_neutral=False):
        window = busy[max(0, a - MARGIN) : b + MARGIN + 1, cols]
        if across_neutral:  # a slip stays to the end, so it may cover the neutral: its step is a difference
            window = window & ~neutral[max(0, a - MARGIN) : b + MARGIN + 1, None]
        return not window.any()

    def occupy(cols, a, b):
        busy[max(0, a - MARGIN) : b + MARGIN + 1, cols] = True

    for kind in kinds:
        made, tries = 0, 0
        while made < per_kind and tries < 2000:
            tries += 1
            j = int(rng.choice(mapped))
            if kind == "swap":
                length = int(rng.integers(10, 91))
            elif kind == "spike":
                length = int(rng.integers(1, 4))
            elif kind == "slip":
                length = None
            else:
                length = int(round(rng.uniform(0.5, 2.0) * rate))
            if kind == "slip":
                a = int(rng.integers(n // 4, n - n // 8))
                b = n - 1
            else:
                a = int(rng.integers(1, n - length - 1))
                b = a + length - 1
            # a slip needs its marker around its start; the others the whole event and a sample each side
            present = np.isfinite(original[a - 1 : (b + 2 if kind != "slip" else a + 2), j]).all()
            if not present:
                continue
            if kind == "swap":
                distance = np.linalg.norm(rest[mapped] - rest[j], axis=1)
                distance[mapped == j] = np.inf
                i = int(mapped[np.argmin(distance)])
                if not free([i, j], a, b) or not np.isfinite(original[a : b + 1, i]).all():
                    continue
                dirty[a : b + 1, i], dirty[a : b + 1, j] = original[a : b + 1, j], original[a : b + 1, i]
                occupy([i, j], a, b)
                events.append({"kind": kind, "markers": {take.marker_names[i], take.marker_names[j]}, "start": a,
                               "end": b, "samples": [(i, a, b), (j, a, b)]})
            else:
                if not free([j], a, b, across_neutral=kind == "slip"):
                    continue
                if kind == "spike":
                    direction = rng.normal(size=(b - a + 1, 3))
                    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
                    dirty[a : b + 1, j] += direction * rng.uniform(5, 20, size=(b - a + 1, 1)) * mm
                elif kind == "slip":
                    direction = rng.normal(size=3)
                    offset = direction / np.linalg.norm(direction) * rng.uniform(4, 8) * mm
                    dirty[a:, j] += np.einsum("fij,j->fi", rotations[a:], offset)
                elif kind == "gap":
                    dirty[a : b + 1, j] = np.nan
                else:  # relabelled: the marker's samples go on under an unlabelled name
                    column = np.full((n, 3), np.nan)
                    column[a : b + 1] = original[a : b + 1, j]
                    dirty[a : b + 1, j] = np.nan
                    extra.append(column)
                    extra_names.append(f"*{len(extra)}")
                occupy([j], a, b)
                events.append({"kind": kind, "markers": {take.marker_names[j]}, "start": a, "end": b,
                               "samples": [(j, a, b)], "partner": extra_names[-1] if kind == "relabelled" else None})
            made += 1
    positions = np.concatenate([dirty, np.stack(extra, axis=1)], axis=1) if extra else dirty
    corrupted = Take(positions, list(take.marker_names) + extra_names, take.frame_rate, units=take.units,
                     up_axis=take.up_axis, source="injected")
    return corrupted, events


def _match(found, injected) -> bool:
    markers = {found["marker"]} | ({found["partner"]} if found.get("partner") and found["kind"] == "swap" else set())
    return (found["kind"] == injected["kind"] and markers <= injected["markers"] | {injected.get("partner")}
            and found["marker"] in injected["markers"] and found["start"] <= injected["end"]
            and found["end"] >= injected["start"])


def score(take, cleaned, found, injected):
    """Per kind: precision, recall, repaired RMS (mm); and the untouched samples' change (mm)."""
    from facedrive.motion.io import UNITS

    to_mm = UNITS[take.units] / UNITS["mm"]
    m = take.n_markers
    original, result = take.positions, cleaned.positions[:, :m]
    corrupt = np.zeros(original.shape[:2], dtype=bool)
    rows = {}
    for kind in KINDS:
        inj = [e for e in injected if e["kind"] == kind]
        got = [e for e in found if e["kind"] == kind]
        if not inj and not got:
            continue
        recalled = sum(any(_match(f, e) for f in got) for e in inj)
        correct = sum(any(_match(f, e) for e in inj) for f in got)
        squared = []
        for e in inj:
            for j, a, b in e["samples"]:
                corrupt[a : b + 1 if kind != "slip" else None, j] = True
                d = (result[a : b + 1, j] - original[a : b + 1, j]) * to_mm
                squared.append(np.sum(d**2, axis=1))
        squared = np.concatenate(squared) if squared else np.zeros(0)
        rows[kind] = dict(injected=len(inj), found=len(got), recalled=recalled, correct=correct, squared=squared)
    both = ~corrupt & np.isfinite(original).all(axis=2)
    change = np.linalg.norm(result[both] - original[both], axis=1) * to_mm
    return rows, change


def relational_fill(positions, j, a, b, neighbours):
    """Rigid-neighbour fill: the rigid motion of the nearest present neighbours carries the marker's last (and next) sample."""
    from facedrive.motion import rigid_fit

    out = np.empty((b - a + 1, 3))
    ends = []
    for f in (a - 1, b + 1):
        ok = [k for k in neighbours if np.isfinite(positions[f, k]).all() and np.isfinite(positions[a : b + 1, k]).all()]
        ends.append((f, ok[:4]))
    for side, (f, ok) in enumerate(ends):
        src = positions[f, ok]
        for t, g in enumerate(range(a, b + 1)):
            R, tr = rigid_fit(src, positions[g, ok])
            value = R @ positions[f, j] + tr
            w = (g - (a - 1)) / (b + 1 - (a - 1))
            out[t] = value * (1 - w) if side == 0 else out[t] + value * w
    return out


def gap_fills(take, gap_take, mesh, mapping, injected, options):
    """Gap-fill RMS (mm) by method for every injected gap, with the gap's length in seconds."""
    from facedrive.clean import clean_take
    from facedrive.motion.io import UNITS

    to_mm = UNITS[take.units] / UNITS["mm"]
    ours = clean_take(mesh, gap_take, mapping, **options).take.positions
    bare = clean_take(mesh, gap_take, mapping, blend=False, **options).take.positions
    rest = np.nanmedian(take.positions, axis=0)
    rows = []
    for e in injected:
        j, a, b = e["samples"][0]
        truth = take.positions[a : b + 1, j]
        own = gap_take.positions[:, j]
        known = np.flatnonzero(np.isfinite(own).all(axis=1))
        frames = np.arange(a, b + 1)
        linear = np.stack([np.interp(frames, known, own[known, c]) for c in range(3)], axis=1)
        spline = CubicSpline(known, own[known])(frames)
        distance = np.linalg.norm(rest - rest[j], axis=1)
        distance[j] = np.inf
        neighbours = [int(k) for k in np.argsort(distance) if np.isfinite(distance[k])]
        relational = relational_fill(gap_take.positions, j, a, b, neighbours)
        rms = {name: float(np.sqrt(np.mean(np.sum((fill - truth) ** 2, axis=1)))) * to_mm
               for name, fill in (("linear", linear), ("cubic spline", spline), ("relational", relational),
                                  ("driver imputation", bare[a : b + 1, j]), ("clean", ours[a : b + 1, j]))}
        rows.append(((b - a + 1) / take.frame_rate, rms))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="bundled,jaw-ict,jaw-makehuman")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--per-kind", type=int, default=8, help="injected events per kind and take (default 8)")
    args = parser.parse_args(argv)
    from facedrive.animate import animate_take
    from facedrive.clean import clean_take
    from facedrive.errors import FaceDriveError
    from facedrive.evaluate import leave_one_out

    for name in args.cases.split(","):
        case = load_case(name)
        if case is None:
            print(f"{name}: needs {JAW} and {MAKEHUMAN} (../shared); skipped", file=sys.stderr)
            continue
        mesh, take, mapping, options = case
        print(f"## {name}: {take.n_frames} frames, {len(mapping)} mapped markers, {take.frame_rate:g} Hz, "
              f"seed {args.seed}\n")
        # fastest of 3 each, interleaved, in this process (a shared machine's load comes and goes)
        inputs = (mesh, take, mapping)
        t_animate = best_time(lambda inputs=inputs, options=options: animate_take(*inputs, **options))
        t_evaluate = best_time(lambda inputs=inputs, options=options: leave_one_out(*inputs, **options))
        t_clean = best_time(lambda inputs=inputs, options=options: clean_take(*inputs, **options))
        cv = leave_one_out(mesh, take, mapping, **options)
        as_is = clean_take(mesh, take, mapping, **options)
        print(f"animate {t_animate:.2f} s; evaluate (sslpa-ltsa, leave-one-out RMS {cv.rms:.4f}) {t_evaluate:.2f} s "
              f"= {t_evaluate / t_animate:.2f}x animate; clean {t_clean:.2f} s = {t_clean / t_animate:.2f}x animate")
        print(f"cleaning the take as it is: {len(as_is.events)} events "
              f"({', '.join(f'{k} {v}' for k, v in as_is.report()['counts'].items() if v)}), "
              f"{int(as_is.changed.sum())} samples changed of {int(np.isfinite(take.positions).all(axis=2).sum())}\n")

        fixed, neutral = fixed_choices(mesh, take, mapping)
        options = {**options, **fixed}
        rotations = _head_rotations(mesh, take, mapping, options)
        changes, totals = [], {}
        for number, kinds in enumerate([*[(k,) for k in KINDS], KINDS]):  # each kind alone, then all together
            rng = np.random.default_rng([args.seed, number])
            dirty, injected = inject(take, mapping, mesh, rotations, rng, args.per_kind, kinds=kinds,
                                     keep_free=neutral, spare=fixed["stable_markers"])
            label = "all kinds" if len(kinds) > 1 else f"{kinds[0]} only"
            try:
                cleaned = clean_take(mesh, dirty, mapping, **options)
            except FaceDriveError as exc:
                print(f"{label}: refused: {exc}")
                continue
            rows, change = score(take, cleaned.take, cleaned.events, injected)
            changes.append(change)
            for kind, r in rows.items():
                total = totals.setdefault((label == "all kinds", kind), dict(injected=0, found=0, recalled=0,
                                                                             correct=0, squared=[]))
                for key in ("injected", "found", "recalled", "correct"):
                    total[key] += r[key]
                total["squared"].append(r["squared"])
        print("| injected | kind | injected | found | precision | recall | repaired RMS (mm) |")
        print("|---|---|---|---|---|---|---|")
        for (together, kind), r in sorted(totals.items()):
            squared = np.concatenate(r["squared"])
            rms = float(np.sqrt(np.nanmean(squared))) if squared.size else float("nan")
            left = int(np.isnan(squared).sum())
            print(f"| {'all kinds at once' if together else 'one kind per take'} | {kind} | {r['injected']} | "
                  f"{r['found']} | {r['correct'] / r['found'] if r['found'] else float('nan'):.2f} | "
                  f"{r['recalled'] / r['injected'] if r['injected'] else float('nan'):.2f} | {rms:.3f}"
                  + (f" ({left} samples left NaN)" if left else "") + " |")
        change = np.concatenate(changes)
        print(f"\nuntouched samples (every run, {len(change)}): change median {np.median(change):.4f} mm, "
              f"p99 {np.percentile(change, 99):.4f} mm, max {change.max():.3f} mm\n")

        gaps_only, gap_events = inject(take, mapping, mesh, rotations, np.random.default_rng(args.seed + 1),
                                       args.per_kind * 2, kinds=("gap",), keep_free=neutral,
                                       spare=fixed["stable_markers"])
        fills = gap_fills(take, gaps_only, mesh, mapping, gap_events, options)
        methods = list(fills[0][1])
        print("| gap length (s) | gaps | " + " | ".join(f"{m} RMS (mm)" for m in methods) + " | clean / spline |")
        print("|---|---|" + "---|" * (len(methods) + 1))
        for low, high in ((0.5, 1.0), (1.0, 1.5), (1.5, 2.01)):
            sel = [r for length, r in fills if low <= length < high]
            if not sel:
                continue
            value = {m: float(np.sqrt(np.mean([r[m] ** 2 for r in sel]))) for m in methods}
            print(f"| {low:g}-{min(high, 2):g} | {len(sel)} | " + " | ".join(f"{value[m]:.3f}" for m in methods)
                  + f" | {value['clean'] / value['cubic spline']:.2f} |")
        print(flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
