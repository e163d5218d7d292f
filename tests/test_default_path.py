"""The default path: the README's commands, run as written, on takes with ground truth.

Each test runs a README command verbatim through the CLI's ``main`` in this process (its
options untouched; on a generated take the files it names are written first, under the names
it uses; tests/test_readme.py runs the same lines in a shell) and the best configuration
measured beside it: the same command with SSLPA-LTSA, the exact neutral frames and the
exact anchors (static vertices of the head's blendshapes). It asserts the mean per-frame
RMS against the truth of the README's command within ``FACTOR`` of the best one, so a
default that makes the default command worse fails here (a flipped ``--method`` default,
or the median-pose neutral on a take where the face rarely rests).

Takes: the bundled one (``facedrive sample-data``), expressive ICT takes (held smiles,
brow raises and lip purses, at rest only in one hold, actor identity != mesh, head motion,
0.1 mm noise, 5 % dropouts), and one such take on the MakeHuman head (../shared; skipped
with a message when absent). Figures and how they were
chosen: docs/animation.md, benchmarks/bench_neutral.py.
"""

from __future__ import annotations

import contextlib
import io
import json
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.test_readme import README, readme_shell_blocks

#: The README's animate command may give at most this times the best configuration's error.
FACTOR = 1.25
ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
MAKEHUMAN = SHARED / "makehuman" / "makehuman_head.npz"


def _readme_commands() -> list[str]:
    """The README's shell command lines, comments dropped, ``a && b`` split."""
    lines = []
    for block in readme_shell_blocks(README.read_text()):
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            if words:
                lines += [" ".join(part) for part in _split_and(words)]
    return lines


def _split_and(words: list[str]) -> list[list[str]]:
    parts, current = [], []
    for word in words:
        if word == "&&":
            parts.append(current)
            current = []
        else:
            current.append(word)
    return parts + [current]


def _readme_command(*, output: str) -> str:
    """The README's ``facedrive animate`` line that writes ``output``."""
    found = [c for c in _readme_commands() if c.startswith("facedrive animate ") and f"-o {output}" in c]
    assert len(found) == 1, f"the README has {len(found)} 'facedrive animate ... -o {output}' lines"
    return found[0]


#: ``facedrive animate`` with no options (the map and the output only): every choice automatic.
DEFAULT_ANIMATE = _readme_command(output="auto.npz")
#: The README's sample command with the exact neutral frames and anchors, streamed to NPZ.
EXPLICIT_ANIMATE = _readme_command(output="take.npz")


def _run(command: str, folder: Path) -> subprocess.CompletedProcess:
    """``command`` (a ``facedrive`` line) through the CLI's ``main`` in this process, from ``folder``.

    The same parser and code as the ``facedrive`` script, without a Python start and the package's import per
    command; tests/test_readme.py runs the same lines as written, in a shell, through the installed script.
    """
    from facedrive.cli import main

    words = shlex.split(command)
    assert words[0] == "facedrive", command
    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(folder), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(words[1:])
    run = subprocess.CompletedProcess(words, code, out.getvalue(), err.getvalue())
    assert run.returncode == 0, f"{command}\n{run.stdout[-2000:]}\n{run.stderr[-2000:]}"
    return run


def _best(command: str, neutral: slice) -> str:
    """``command`` with the best configuration: SSLPA-LTSA, exact neutral frames, exact anchors, to best.npz."""
    words = shlex.split(command)
    output = words.index("-o")
    words[output + 1] = "best.npz"
    for option in ("--method", "--neutral-frames", "--anchors"):
        if option in words:
            at = words.index(option)
            del words[at:at + 2]
    return shlex.join(words + ["--method", "sslpa-ltsa", "--neutral-frames", f"{neutral.start}:{neutral.stop}",
                               "--anchors", "anchors.txt"])


def _output(command: str) -> str:
    words = shlex.split(command)
    return words[words.index("-o") + 1]


def _mean_rms(path: Path, truth: np.ndarray) -> float:
    from facedrive.export import read_point_cache

    frames, _, _ = read_point_cache(path)
    assert frames.shape == truth.shape, (frames.shape, truth.shape)
    return float(np.sqrt(((np.asarray(frames, dtype=np.float64) - truth) ** 2).sum(axis=2).mean(axis=1)).mean())


def _check(folder: Path, command: str, neutral: slice, truth: np.ndarray, label: str) -> tuple[float, float]:
    """Run ``command`` and the best configuration in ``folder``; assert the factor; return both errors (cm)."""
    run = _run(command, folder)
    _run(_best(command, neutral), folder)
    error = _mean_rms(folder / _output(command), truth)
    best = _mean_rms(folder / "best.npz", truth)
    print(f"{label}: {command!r} {error:.4f} cm, best {best:.4f} cm ({error / best:.2f}x)")
    assert error <= FACTOR * best, (
        f"{label}: '{command}' gives a mean per-frame RMS of {error:.4f} cm against the truth, "
        f"{error / best:.2f}x the {best:.4f} cm of SSLPA-LTSA with exact neutral frames and anchors "
        f"(at most {FACTOR}x)\n{run.stderr[-1500:]}")
    return error, best


# ------------------------------------------------------------------------ the bundled take


@pytest.fixture(scope="module")
def sample(tmp_path_factory) -> Path:
    """One ``facedrive sample-data`` folder, made by the README's own command, for the module."""
    root = tmp_path_factory.mktemp("readme")
    sample_command = next(c for c in _readme_commands() if c.startswith("facedrive sample-data"))
    _run(sample_command, root)
    folder = root / shlex.split(sample_command)[shlex.split(sample_command).index("-o") + 1]
    assert (folder / "take.c3d").is_file()
    return folder


@pytest.fixture(scope="module")
def bundled_truth():
    from facedrive.datasets import load_face_model
    from facedrive.motion import load_bundled_take

    synthetic = load_bundled_take()
    return synthetic.ground_truth(load_face_model()), synthetic.neutral_frames


@pytest.mark.slow
@pytest.mark.parametrize("command", [DEFAULT_ANIMATE, EXPLICIT_ANIMATE], ids=["no-options", "sample"])
def test_the_readme_animate_command_on_the_bundled_take(sample, bundled_truth, command):
    truth, neutral = bundled_truth
    _check(sample, command, neutral, truth, "bundled take")


@pytest.mark.slow
def test_the_readme_drive_command_on_the_sample_frame(sample):
    from facedrive.mesh import load_mesh

    command = next(c for c in _readme_commands() if c.startswith("facedrive drive ") and "--target" in c)
    truth = load_mesh(sample / "expression.obj").vertices
    _run(command, sample)
    _run(f"{command} --anchors anchors.txt -o best.ply", sample)  # the last -o wins
    error = np.sqrt(((load_mesh(sample / _output(command)).vertices - truth) ** 2).sum(axis=1).mean())
    best = np.sqrt(((load_mesh(sample / "best.ply").vertices - truth) ** 2).sum(axis=1).mean())
    print(f"drive: {error:.4f} cm, with the exact anchors {best:.4f} cm ({error / best:.2f}x)")
    assert error <= FACTOR * best, f"'{command}': RMS {error:.4f} cm, {error / best:.2f}x the exact anchors' {best:.4f} cm"


# ------------------------------------------------------------------------ generated expressive takes


def _write_take(folder: Path, mesh, take, marker_map: dict, anchors: np.ndarray) -> None:
    """The files the README's animate commands name, for a generated take."""
    from facedrive.mesh import save_mesh
    from facedrive.motion import write_c3d, write_marker_map

    folder.mkdir()
    save_mesh(folder / "neutral.obj", mesh)
    write_c3d(folder / "take.c3d", take)
    write_marker_map(folder / "marker-map.json", marker_map)
    (folder / "anchors.txt").write_text("".join(f"{int(v)}\n" for v in anchors))


@pytest.mark.slow
@pytest.mark.parametrize("place, fraction", [("middle", 0.15), ("end", 0.3)])
def test_the_default_command_on_an_expressive_ict_take(tmp_path, face_model, place, fraction):
    from facedrive.datasets import static_vertices
    from facedrive.motion import synthesize_take

    synthetic = synthesize_take(seed=7, duration_s=6.0, performance="expressive", neutral_fraction=fraction,
                                neutral_at=place, noise_mm=0.1, dropout_rate=0.05, actor_identity_seed=5,
                                target_identity_seed=2)
    mesh = face_model.mesh(synthetic.target_neutral(face_model))
    anchors = static_vertices(face_model, exclude=list(synthetic.marker_map.values()))
    _write_take(tmp_path / "take", mesh, synthetic.take, synthetic.marker_map, anchors)
    _check(tmp_path / "take", DEFAULT_ANIMATE, synthetic.neutral_frames, synthetic.ground_truth(face_model),
           f"expressive ICT take, neutral {fraction:.0%} at the {place}")


@pytest.mark.slow
def test_the_default_command_on_an_expressive_makehuman_take(tmp_path):
    if not MAKEHUMAN.is_file():
        pytest.skip(f"the MakeHuman head {MAKEHUMAN} is not present (../shared)")
    from facedrive.datasets.sampling import farthest_point_sample
    from facedrive.mesh import Mesh
    from facedrive.motion.synthetic import blendshape_marker_vertices, synthesize_blendshape_take

    with np.load(MAKEHUMAN) as data:
        neutral, faces = data["neutral"].astype(np.float64), data["faces"].astype(np.int64)
        deltas, names = data["deltas"].astype(np.float64), [str(n) for n in data["names"]]
    held = json.loads((ROOT / "benchmarks" / "data" / "held_expressions_makehuman.json").read_text())
    markers = blendshape_marker_vertices(neutral, deltas, count=60)
    synthetic = synthesize_blendshape_take(neutral, deltas, names, markers, held["held"], blinks=held["blinks"],
                                           seed=3, duration_s=6.0, neutral_fraction=0.2, neutral_at="middle",
                                           actor_scale=1.05)
    # exact anchors: vertices no expression moves, spread out
    static = np.setdiff1d(np.flatnonzero(np.linalg.norm(deltas, axis=2).max(axis=0) <= 1e-3), markers)
    anchors = np.concatenate([static[:1], farthest_point_sample(neutral, static, static[:1], 47)])
    _write_take(tmp_path / "take", Mesh(neutral, faces), synthetic.take, synthetic.marker_map, anchors)
    _check(tmp_path / "take", DEFAULT_ANIMATE, synthetic.neutral_frames, synthetic.ground_truth(),
           "expressive MakeHuman take, neutral 20% in the middle")


# parsed defaults against the library's: tests/test_cli_options.py


def test_the_commands_are_found_in_the_readme():
    assert "--neutral-frames" not in DEFAULT_ANIMATE and "--anchors" not in DEFAULT_ANIMATE
    assert "--method" not in DEFAULT_ANIMATE and "--method" not in EXPLICIT_ANIMATE
    assert _best(EXPLICIT_ANIMATE, slice(0, 30)).endswith("--method sslpa-ltsa --neutral-frames 0:30 --anchors anchors.txt")
