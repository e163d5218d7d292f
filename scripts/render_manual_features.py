"""Render the manual feature sets for checking by eye (matplotlib, headless).

Run from the repository root:

    python scripts/render_manual_features.py [--cache-dir DIR]

Writes ``docs/img/manual_features.png`` (the full skin, front view, with the 120-point
manual set coloured by part) and ``docs/img/resolutions.png`` (the sparse, mediate and
dense faces with their 30, 60 and 120 manual vertices mapped onto them).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from facedrive.datasets import load_face_model  # noqa: E402
from facedrive.datasets.features import MANUAL_COUNTS, _manual_data, manual_features, manual_points  # noqa: E402
from facedrive.datasets.resolutions import load_resolution  # noqa: E402
from facedrive.mesh import atomic_write, triangulate  # noqa: E402

LIGHT = np.array([0.3, 0.4, 1.0]) / np.linalg.norm([0.3, 0.4, 1.0])
COLOURS = {
    "jaw": "tab:brown", "brow": "tab:orange", "nose_bridge": "tab:purple", "nose_base": "tab:pink",
    "eye": "tab:blue", "lip_outer": "tab:red", "lip_inner": "magenta", "cheek": "tab:green",
    "chin": "gold", "forehead": "tab:cyan",
}


def part_of(region: str) -> str:
    """Region without its side: ``eye_r`` -> ``eye``."""
    return region[:-2] if region.endswith(("_r", "_l")) else region


def draw_face(ax, vertices: np.ndarray, tris: np.ndarray, edges: bool) -> None:
    """Front view (looking down -z), painter's order, Lambert shading."""
    p = vertices[tris]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    normal = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-12)
    order = np.argsort(p[:, :, 2].mean(axis=1), kind="stable")
    order = order[normal[order, 2] > 0]
    shade = np.clip(normal[order] @ LIGHT, 0.0, 1.0)
    colours = plt.cm.gray(0.35 + 0.6 * shade)
    ax.add_collection(PolyCollection(p[order][:, :, :2], facecolors=colours,
                                     edgecolors="k" if edges else colours, linewidths=0.15 if edges else 0.0))
    ax.set_xlim(-9.5, 9.5)
    ax.set_ylim(-10.5, 11.0)
    ax.set_aspect("equal")
    ax.axis("off")


def save(fig, path: Path, dpi: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight"))
    plt.close(fig)
    print(f"wrote {path.relative_to(ROOT)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache-dir", type=Path, default=None)
    args = ap.parse_args()
    model = load_face_model()
    region = _manual_data()["region"]

    idx, names = manual_points(120)
    fig, ax = plt.subplots(figsize=(9, 10))
    draw_face(ax, model.neutral, triangulate(model.faces), edges=False)
    parts = [part_of(region[n]) for n in names]
    pos = model.neutral[idx]
    for part in dict.fromkeys(parts):
        sel = np.array([q == part for q in parts])
        ax.scatter(pos[sel, 0], pos[sel, 1], s=22, c=COLOURS[part], edgecolors="k", linewidths=0.4,
                   label=f"{part} ({int(sel.sum())})", zorder=3)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    ax.set_title("ICT skin (11,248 vertices): manual set of 120 feature vertices")
    save(fig, ROOT / "docs" / "img" / "manual_features.png", dpi=110)

    fig, axes = plt.subplots(1, 3, figsize=(18, 7.5))
    for ax, name in zip(axes, ("sparse", "mediate", "dense"), strict=True):
        low = load_resolution(name, cache_dir=args.cache_dir)
        feat, feat_names = manual_features(name, model=low)
        draw_face(ax, low.neutral, low.faces, edges=True)
        colours = [COLOURS[part_of(region[n])] for n in feat_names]
        ax.scatter(low.neutral[feat, 0], low.neutral[feat, 1], s=18, c=colours, edgecolors="k",
                   linewidths=0.4, zorder=3)
        ax.set_title(f"{name}: {low.n_vertices} vertices, {MANUAL_COUNTS[name]} manual features")
    save(fig, ROOT / "docs" / "img" / "resolutions.png", dpi=80)


if __name__ == "__main__":
    main()
