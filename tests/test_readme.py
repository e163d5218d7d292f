"""The README's shell blocks run as written, in an empty folder (pip install lines left out)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_shell_blocks(text: str) -> list[str]:
    """The ```bash blocks of a Markdown text, without the lines that install packages."""
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.S)
    return ["\n".join(line for line in block.splitlines() if not line.lstrip().startswith("pip install"))
            for block in blocks]


def test_the_extractor_finds_the_blocks_and_drops_installs():
    text = "x\n```bash\npip install .\nfacedrive demo\n```\n```python\nno\n```\n```bash\nls\n```\n"
    blocks = readme_shell_blocks(text)
    assert blocks == ["facedrive demo", "ls"]


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("blender") is None,
                    reason="the README's FBX and Blender commands need Blender (apt-get install blender python3-numpy)")
def test_readme_commands_run_verbatim(tmp_path):
    blocks = readme_shell_blocks(README.read_text())
    assert any("facedrive sample-data" in block for block in blocks)
    script = "set -euo pipefail\n" + "\n".join(blocks) + "\n"
    # the facedrive of this interpreter, first on PATH
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "MPLBACKEND": "Agg"}
    run = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, f"README commands failed:\n{run.stdout[-3000:]}\n{run.stderr[-3000:]}"
    sample = tmp_path / "sample"
    for name in ("driven.obj", "driven.ply", "take.glb", "take.gif", "take.usdc", "take.fbx", "curves.csv", "rig.glb",
                 "review.html", "facedrive_import.py"):
        assert (sample / name).is_file() and (sample / name).stat().st_size > 0, name
    assert "rms" in run.stdout
    header = (sample / "curves.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["Timecode", "BlendShapeCount", "EyeBlinkLeft"] and len(header) == 63
    assert "imported take.fbx" in run.stdout and "vertex order checked" in run.stdout  # Blender read the FBX
