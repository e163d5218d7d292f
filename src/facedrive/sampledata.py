"""``facedrive sample-data``: the inputs that the README's commands name, from the bundled data.

Everything comes from inside the package (the ICT-FaceKit skin subset and the bundled
synthetic take, MIT licence), so the commands run offline on a fresh install:

============================ ===============================================================
``neutral.obj``              the mesh to animate: another ICT identity's neutral, with UVs (cm)
``take.c3d``                 the bundled 10 s synthetic mocap take (mm, 30 fps)
``marker-map.json``          marker name -> vertex of ``neutral.obj`` (for ``--map``)
``anchors.txt``              static vertices on the back of the head, one index a line
                             (for ``--anchors``: no marker reaches them)
``markers.txt``              the mapped vertices as an index list (for ``drive --markers``)
``frame.csv``                one frame's marker positions on the mesh, ``x,y,z`` rows in
                             ``markers.txt`` order (for ``drive --positions``)
``expression.obj``           that frame's ground-truth face (for ``drive --target``)
``rig.npz``                  the ICT expression blendshapes as a rig: ``names`` and
                             ``deltas`` (K, N, 3) (for ``animate --rig``)
``README.txt``               what each file is, and the neutral frames of the take
============================ ===============================================================
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .errors import FaceDriveError
from .files import atomic_write, confined_output

__all__ = ["SAMPLE_FILES", "write_sample_data"]

#: The files :func:`write_sample_data` writes, in the order it writes them.
SAMPLE_FILES = ("neutral.obj", "take.c3d", "marker-map.json", "anchors.txt", "markers.txt", "frame.csv",
                "expression.obj", "rig.npz", "README.txt")
#: The take frame whose positions and ground truth become frame.csv and expression.obj.
_EXAMPLE_FRAME = 150


def write_sample_data(folder) -> dict[str, Path]:
    """Write the sample inputs into ``folder`` (created if needed; existing sample files replaced).

    Parameters
    ----------
    folder : str or Path

    Returns
    -------
    dict of str -> Path
        File name -> path, in :data:`SAMPLE_FILES` order.

    Raises
    ------
    FaceDriveError
        If ``folder`` exists and is not a folder, or its parent does not exist.

    Examples
    --------
    >>> from facedrive.sampledata import write_sample_data
    >>> files = write_sample_data("/tmp/facedrive-sample")  # doctest: +SKIP
    >>> sorted(files)[:3]  # doctest: +SKIP
    ['README.txt', 'anchors.txt', 'expression.obj']
    """
    from .datasets import load_face_model, static_vertices
    from .mesh import save_mesh
    from .motion import load_bundled_take
    from .motion.synthetic import bundled_take_paths

    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise FaceDriveError(f"-o {folder}: exists and is not a folder")
    parent = folder.parent if str(folder.parent) else Path(".")
    if not parent.is_dir():
        raise FaceDriveError(f"-o {folder}: the folder {parent} does not exist")
    folder.mkdir(exist_ok=True)
    model = load_face_model()
    synthetic = load_bundled_take()
    mesh = model.mesh(synthetic.target_neutral(model))
    mapping = {name: int(v) for name, v in synthetic.marker_map.items()}
    anchors = static_vertices(model, exclude=list(mapping.values()))
    markers = np.array(list(mapping.values()))
    truth = synthetic.ground_truth(model, frames=slice(_EXAMPLE_FRAME, _EXAMPLE_FRAME + 1))[0]
    # a symlink planted at one of the names (or on the way) is refused, never written through
    paths = {name: folder / name for name in SAMPLE_FILES}
    for name in SAMPLE_FILES:
        confined_output(folder, name, what=f"-o {folder}:")
    take_bytes = bundled_take_paths()["take"].read_bytes()
    neutral = synthetic.neutral_frames

    save_mesh(paths["neutral.obj"], mesh)
    atomic_write(paths["take.c3d"], lambda tmp: tmp.write_bytes(take_bytes))
    atomic_write(paths["marker-map.json"], lambda tmp: tmp.write_text(json.dumps(mapping, indent=1) + "\n"))
    atomic_write(paths["anchors.txt"], lambda tmp: tmp.write_text("".join(f"{int(v)}\n" for v in anchors)))
    atomic_write(paths["markers.txt"], lambda tmp: tmp.write_text("".join(f"{int(v)}\n" for v in markers)))
    atomic_write(paths["frame.csv"], lambda tmp: tmp.write_text(
        "x,y,z\n" + ("%.6f,%.6f,%.6f\n" * len(markers)) % tuple(truth[markers].ravel())))
    save_mesh(paths["expression.obj"], mesh, truth)

    def write_rig(tmp: Path) -> None:
        with open(tmp, "wb") as handle:  # a handle: numpy would append .npz to a bare name
            np.savez(handle, names=np.array(model.expression_names), deltas=model.expressions.astype(np.float32))

    atomic_write(paths["rig.npz"], write_rig)
    readme = (
        "facedrive sample data (ICT-FaceKit skin subset and a synthetic take, MIT licence)\n\n"
        f"neutral.obj      the mesh to animate ({mesh.n_vertices} vertices, quads, UVs; cm, Y up)\n"
        f"take.c3d         {synthetic.take.n_frames} frames at {synthetic.take.frame_rate:g} fps, "
        f"{len(synthetic.take.marker_names)} markers (mm); the actor's neutral is frames "
        f"{neutral.start}:{neutral.stop} (--neutral-frames {neutral.start}:{neutral.stop})\n"
        "marker-map.json  marker name -> vertex of neutral.obj (--map)\n"
        f"anchors.txt      {len(anchors)} static vertices at the back of the head (--anchors)\n"
        f"markers.txt      the {len(markers)} mapped vertices, one index a line (drive --markers)\n"
        f"frame.csv        frame {_EXAMPLE_FRAME}'s marker positions on the mesh (drive --positions)\n"
        f"expression.obj   frame {_EXAMPLE_FRAME}'s ground-truth face (drive --target)\n"
        f"rig.npz          the {len(model.expression_names)} ICT expression blendshapes (animate --rig); the take "
        "was made from these same shapes, so a fit to them is a best case\n"
    )
    atomic_write(paths["README.txt"], lambda tmp: tmp.write_text(readme))
    return paths
