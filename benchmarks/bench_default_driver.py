"""Issue 16: what the one default driver gives ``facedrive animate`` on the bundled take, against the other SSLPA.

Runs the pipeline as ``facedrive animate`` runs it with every default (automatic neutral,
stable markers and anchors) except the driver, on the bundled synthetic take, and prints
the mean per-frame RMS against the take's ground truth (cm) for each SSLPA driver, with
the ratio to the default measured in the same process.

    PYTHONPATH=src python benchmarks/bench_default_driver.py
"""

from __future__ import annotations

import numpy as np

from facedrive.animate import DriverConfig, TakePreparation, build_take_driver, drive_take, prepare_take
from facedrive.datasets import load_face_model
from facedrive.drivers import DEFAULT_DRIVER
from facedrive.motion import load_bundled_take


def main() -> None:
    synthetic = load_bundled_take()
    model = load_face_model()
    mesh = model.mesh(synthetic.target_neutral())
    truth = synthetic.ground_truth()
    prepared = prepare_take(mesh, synthetic.take, synthetic.marker_map, TakePreparation())
    results = {}
    for method in (DEFAULT_DRIVER, "sslpa-lle"):
        frames = drive_take(build_take_driver(DriverConfig(method), prepared), prepared).frames
        per_frame = np.sqrt(np.mean(np.sum((frames - truth) ** 2, axis=2), axis=1))
        results[method] = float(per_frame.mean())
    for method, value in results.items():
        print(f"{method}: mean per-frame RMS {value:.4f} cm ({value / results[DEFAULT_DRIVER]:.2f}x the default)")


if __name__ == "__main__":
    main()
