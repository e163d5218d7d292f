"""Landmark markers found among a take's markers (facedrive.landmarks.find_landmark_markers), scored per landmark.

Takes: the real jaw take (../shared/data/animface, CC BY-SA; its marker names are the
truth: NoseHead, Chin, Mouth_Lend/Rend, Leye/Reye_Outside -- used for scoring only), ICT
synthetic talk takes (``synthesize_take``, seeded actors; 100 markers) and MakeHuman
blendshape takes (``synthesize_blendshape_take``, 60 farthest-point markers). On a synthetic
take the truth is geometric: the marker bound nearest to the landmark's true vertex
(benchmarks/data/landmarks_<head>.json) on the actor's neutral; the score is the distance
(cm) of the chosen marker's vertex from that vertex, beside the best any marker could do.
No declared up axis is given (``register`` gives the mesh's): the motion alone says which way
is up.

    PYTHONPATH=src python benchmarks/bench_landmark_markers.py [--seeds 3] [--markdown]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from facedrive.landmarks import LANDMARK_NAMES, find_landmark_markers
from facedrive.motion import read_take, stabilise
from facedrive.motion.auto import choose_neutral_frames, choose_stable_markers

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
DATA = ROOT / "benchmarks" / "data"
REAL = {"nose_tip": "NoseHead", "chin": "Chin", "mouth_left": "Mouth_Lend", "mouth_right": "Mouth_Rend",
        "eye_outer_left": "Leye_Outside", "eye_outer_right": "Reye_Outside"}
MARKER_LANDMARK = {v: k for k, v in REAL.items()}


def _truth(head):
    return {MARKER_LANDMARK[m]: int(v) for m, v in json.loads((DATA / f"landmarks_{head}.json").read_text()).items()}


def _prepared(take):
    positions = stabilise(take, stable_markers=choose_stable_markers(take).names).positions
    neutral = positions[choose_neutral_frames(positions, take.frame_rate).frames].mean(axis=0)
    seen = np.isfinite(neutral).all(axis=1)
    return positions[:, seen], neutral[seen], [n for n, k in zip(take.marker_names, seen, strict=True) if k]


def takes(seeds: int):
    """(label, take, score(landmark, marker name) -> (cm or None, best cm or None, hit))."""
    path = SHARED / "animface" / "jaw.c3d"
    if path.exists():
        yield "real jaw take (41 markers)", read_take(path), lambda lm, m: (None, None, m == REAL[lm])
    from facedrive.datasets import load_face_model
    from facedrive.motion import synthesize_take

    model = load_face_model()
    ict = _truth("ict")
    for seed in range(seeds):
        synthetic = synthesize_take(seed=seed, duration_s=8.0, actor_identity_seed=10 + seed, model=model)
        yield (f"ict synthetic talk, seed {seed} (100 markers)", synthetic.take,
               _geometric(synthetic.marker_map, model.face(identity_weights=synthetic.actor_identity_weights), ict))
    mh_model = SHARED / "makehuman" / "makehuman_head.npz"
    if mh_model.exists():
        from facedrive.motion.synthetic import blendshape_marker_vertices, synthesize_blendshape_take

        with np.load(mh_model) as data:
            neutral, deltas = data["neutral"].astype(np.float64), data["deltas"].astype(np.float64)
            names = [str(n) for n in data["names"]]
        held = json.loads((DATA / "held_expressions_makehuman.json").read_text())
        markers = blendshape_marker_vertices(neutral, deltas, count=60)
        for seed in range(seeds):
            synthetic = synthesize_blendshape_take(neutral, deltas, names, markers, held["held"],
                                                   blinks=held["blinks"], seed=200 + seed, duration_s=8.0)
            yield (f"makehuman synthetic, seed {seed} (60 markers)", synthetic.take,
                   _geometric(synthetic.marker_map, neutral, _truth("makehuman")))


def _geometric(marker_map, actor, truth):
    vertex = {name: int(v) for name, v in marker_map.items()}

    def score(landmark, marker):
        true = actor[truth[landmark]]
        best = min(np.linalg.norm(actor[v] - true) for v in vertex.values())
        cm = float(np.linalg.norm(actor[vertex[marker]] - true))
        return cm, float(best), cm <= best + 1e-9
    return score


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--markdown", action="store_true")
    args = parser.parse_args()
    header = ["take"] + list(LANDMARK_NAMES)
    print("| " + " | ".join(header) + " |\n|" + "---|" * len(header) if args.markdown else "  ".join(header))
    hits = {n: [0, 0] for n in LANDMARK_NAMES}
    for label, take, score in takes(args.seeds):
        positions, neutral, names = _prepared(take)
        try:
            found = find_landmark_markers(neutral, names, positions)
        except Exception as error:  # a refused take is a row of the table
            print(f"| {label} | FAILED: {error} |" if args.markdown else f"{label}  FAILED: {error}")
            continue
        cells = []
        for landmark in LANDMARK_NAMES:
            hits[landmark][1] += 1
            marker = found.markers.get(landmark)
            if marker is None:
                cells.append("not looked for")
                continue
            cm, best, hit = score(landmark, marker)
            hits[landmark][0] += hit
            where = "" if cm is None else f" {cm:.2f} cm (best {best:.2f})"
            cells.append(f"{'hit' if hit else 'MISS'} {marker}{where} c={found.confidence[landmark]:.2f}")
        print(("| " + " | ".join([label] + cells) + " |") if args.markdown else "  ".join([label] + cells),
              flush=True)
    print("\nhits per landmark: " + ", ".join(f"{n} {h}/{t}" for n, (h, t) in hits.items()))


if __name__ == "__main__":
    main()
