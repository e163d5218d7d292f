"""The landmark picker page (facedrive.export.picker, ``facedrive landmarks --pick``), also in headless Chromium."""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

import facedrive as fd
from facedrive.cli import main
from facedrive.errors import FaceDriveError
from facedrive.export import write_picker_page
from facedrive.landmarks import LANDMARK_NAMES

from tests.helpers import quad_grid

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
          "--disable-background-networking", "--disable-component-update", "--disable-sync",
          "--enable-unsafe-swiftshader", "--window-size=480,360"]
HOSTILE_NAME = "x<!--<script>__DATA__ __TITLE__ \"q' \u2028\u2029 ${alert(1)}.obj"

# driven through the page's own API once the page's module has run (module scripts run in document order)
_DRIVE = """<script type="module">
const out = document.createElement('pre'); out.id = 'drive'; document.body.appendChild(out);
try {
  const api = window.facedrivePicker;
  const before = api.landmarks();
  const nose = before.nose_tip, [x, y] = api.screenOf(nose);
  api.select('nose_tip');
  const clicked = api.pickAt(x, y);
  api.select('mouth_left');
  api.pickVertex(__VERTEX__);
  let refused = null;
  try { api.pickVertex(-1); } catch (error) { refused = String(error.message); }
  const saved = api.save();
  out.textContent = JSON.stringify({ ready: api.ready, before, clicked, nose, saved, refused,
                                     selected: api.selected(), after: api.landmarks() });
} catch (error) { out.textContent = JSON.stringify({ failed: String(error) }); }
</script>
</body>"""


def _run(page, profile) -> tuple[dict, dict]:
    """The page's own report and what the driving script found, from Chromium's DOM."""
    run = subprocess.run([CHROMIUM, *_FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=4000",
                          "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=180)
    report = re.search(r'<pre id="report"[^>]*>([^<]*)</pre>', run.stdout)
    drive = re.search(r'<pre id="drive">([^<]*)</pre>', run.stdout)
    assert report and drive, run.stdout[-2000:] + run.stderr[-2000:]
    return json.loads(html.unescape(report.group(1))), json.loads(html.unescape(drive.group(1)))


def _with_driver(page, vertex):
    text = page.read_text(encoding="utf-8")
    assert text.count("</body>") == 1
    driven = page.with_name("driven.html")
    driven.write_text(text.replace("</body>", _DRIVE.replace("__VERTEX__", str(vertex))), encoding="utf-8")
    return driven


def _script_data(page_text):
    found = re.search(r'<script type="application/json" id="facedrive-data">(.*?)</script', page_text, re.S)
    return json.loads(found.group(1))


def test_the_page_holds_the_landmarks_and_escapes_the_name(tmp_path):
    grid = quad_grid(6, 5)
    names = ["a", "b", "c"]
    page = write_picker_page(tmp_path / "p.html", grid, names, vertices={"a": 3, "b": 7},
                             confidence={"a": 0.9, "b": 0.2}, title=HOSTILE_NAME)
    assert page.placed == 2 and page.n_vertices == grid.n_vertices
    text = page.path.read_text(encoding="utf-8")
    data = _script_data(text)  # the JSON element ends where it should, whatever the name holds
    assert data["title"] == HOSTILE_NAME and data["landmarks"] == {"a": 3, "b": 7, "c": None}
    assert data["confidence"] == {"a": 0.9, "b": 0.2, "c": None}
    assert html.unescape(re.search(r"<title>(.*?)</title>", text, re.S).group(1)) == \
        f"{HOSTILE_NAME} - facedrive landmarks"
    assert "http://" not in text.split("<body>")[1].split('<script type="module">')[0]  # nothing fetched
    with pytest.raises(FaceDriveError, match="the mesh has 30 vertices"):
        write_picker_page(tmp_path / "q.html", grid, names, vertices={"a": 30})
    with pytest.raises(FaceDriveError, match="must end in .html"):
        write_picker_page(tmp_path / "q.json", grid, names)
    assert not (tmp_path / "q.html").exists() and not (tmp_path / "q.json").exists()


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
def test_moving_a_landmark_through_the_page_api_changes_the_saved_file(tmp_path):
    """Loads with a hostile file name, shows the landmarks, a click and a picked vertex move them, save() has them."""
    grid = quad_grid(9, 8, bump=0.4)
    detected = dict(zip(LANDMARK_NAMES, [10, 13, 16, 28, 31, 34], strict=True))  # inside the grid
    frame = np.eye(3)
    page = write_picker_page(tmp_path / "p.html", grid, LANDMARK_NAMES, vertices=detected,
                             confidence={name: 0.3 + 0.1 * k for k, name in enumerate(LANDMARK_NAMES)},
                             frame=frame, title=HOSTILE_NAME).path
    report, drive = _run(_with_driver(page, 40), tmp_path / "profile")
    assert report["errors"] == [] and report["ready"], report
    assert report["title"] == HOSTILE_NAME  # the data parsed, the string unchanged
    assert "failed" not in drive, drive
    assert drive["before"] == detected  # the detections are shown
    # a click at the nose's own place on screen picks the nose's vertex (the nearest corner of the triangle hit)
    assert drive["clicked"] == drive["nose"] == detected["nose_tip"]
    assert drive["refused"] == "no vertex -1"
    saved = json.loads(drive["saved"])
    assert list(saved) == list(LANDMARK_NAMES)
    assert saved == {**detected, "mouth_left": 40} == drive["after"] == report["landmarks"]
    assert report["saved"] == drive["saved"]


def test_landmarks_pick_refuses_a_json_output(tmp_path, capsys):
    mesh_path = tmp_path / "grid.obj"
    fd.save_mesh(mesh_path, quad_grid(4, 4))
    assert main(["landmarks", str(mesh_path), "--pick", "-o", str(tmp_path / "lm.json")]) == 2
    assert "-o" in capsys.readouterr().err and not (tmp_path / "lm.json").exists()


def test_landmarks_pick_on_a_mesh_with_no_face_opens_with_none_placed(tmp_path, capsys):
    mesh_path = tmp_path / "grid.obj"
    fd.save_mesh(mesh_path, quad_grid(12, 10))
    out = tmp_path / "picker.html"
    assert main(["landmarks", str(mesh_path), "--pick", "-o", str(out)]) == 0
    data = _script_data(out.read_text(encoding="utf-8"))
    assert data["landmarks"] == dict.fromkeys(LANDMARK_NAMES) and data["names"] == list(LANDMARK_NAMES)
    assert "not found" in data["message"] and "0 of 6 landmarks placed" in capsys.readouterr().out


@pytest.mark.heavy
@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
def test_landmarks_pick_of_the_ict_head_in_headless_chromium(tmp_path, face_model, capsys):
    mesh_path = tmp_path / HOSTILE_NAME
    fd.save_mesh(mesh_path, face_model.mesh())
    out = tmp_path / "picker.html"
    assert main(["landmarks", str(mesh_path), "--pick", "-o", str(out)]) == 0
    detected = _script_data(out.read_text(encoding="utf-8"))["landmarks"]
    report, drive = _run(_with_driver(out, 100), tmp_path / "profile")
    assert report["errors"] == [] and report["ready"] and report["title"] == HOSTILE_NAME, report
    assert drive["before"] == detected and list(detected) == list(LANDMARK_NAMES)
    # the nose tip faces the viewer: clicking where it shows picks it back
    assert drive["clicked"] == detected["nose_tip"]
    assert json.loads(drive["saved"]) == {**detected, "mouth_left": 100}
