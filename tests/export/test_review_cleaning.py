"""The review page shows a take's cleaning: residuals over time, events, repaired samples, the face's error."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from types import SimpleNamespace

import numpy as np
import pytest

from facedrive.errors import FaceDriveError
from facedrive.export import write_glb, write_review_page
from facedrive.export.review import cleaning_events, surface_spread
from facedrive.motion import MarkerBinding, Take, write_take

from tests.helpers import quad_grid

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
          "--disable-background-networking", "--disable-component-update", "--disable-sync",
          "--enable-unsafe-swiftshader", "--window-size=640,480"]
N_FRAMES = 30
MARKERS = np.array([0, 3, 8, 11, 14, 20])  # vertices of a 5 x 5 grid


def _data(page) -> dict:
    text = page.read_text(encoding="utf-8")
    return json.loads(re.search(r'<script type="application/json" id="facedrive-data">(.*?)</script>', text,
                                re.S).group(1))


def cleaned_take(tmp_path, names):
    """A GLB, its take and map on a small grid, and prepare / predict callables standing in for the pipeline's.

    The take's markers sit on the GLB's frames; the "prediction" of marker j is its position moved by
    0.01 * (j + 1) mesh units along x, so each marker's leave-one-out residual is known exactly.
    """
    grid = quad_grid(5, 5)
    frames = grid.vertices + np.linspace(0, 1, N_FRAMES)[:, None, None] * [0, 0, 0.2]
    write_glb(tmp_path / "take.glb", grid, frames, 30.0, meters_per_unit=0.01)
    positions = frames[:, MARKERS] * 10.0  # mm
    positions[7, 2] = np.nan
    write_take(tmp_path / "take.npz", Take(positions, list(names), 30.0, units="mm"))
    (tmp_path / "map.json").write_text(json.dumps({n: int(v) for n, v in zip(names, MARKERS, strict=True)}))

    def prepare(mesh, take, mapping, units):
        assert units == "cm"
        return SimpleNamespace(positions=take.positions / 10.0, binding=MarkerBinding(list(names), MARKERS, mesh))

    def predict(prepared):
        shift = np.zeros((len(names), 3))
        shift[:, 0] = 0.01 * (np.arange(len(names)) + 1)
        return prepared.positions + shift

    return dict(glb=tmp_path / "take.glb", take=tmp_path / "take.npz", marker_map=tmp_path / "map.json",
                prepare=prepare, predict=predict)


def report(names):
    return {"events": [{"marker": names[1], "kind": "swap", "start": 4, "end": 9, "partner": names[2],
                        "size_mm": 7.5, "confidence": 0.9},
                       {"marker": names[3], "kind": "spike", "start": 20, "end": 21, "size_mm": 12.0,
                        "confidence": 1.0, "expected_error_mm": 0.4, "ignored": "x"},
                       {"marker": names[0], "kind": "gap", "start": 12, "end": 16, "size_mm": 0.0,
                        "confidence": 1.0}]}


NAMES = ["m0", "m1", "m2", "m3", "m4", "m5"]


def test_page_carries_residuals_events_repaired_samples_and_the_face_field(tmp_path):
    inputs = cleaned_take(tmp_path, NAMES)
    glb = inputs.pop("glb")
    page = write_review_page(tmp_path / "page.html", glb, cleaning=report(NAMES), **inputs)
    shown = _data(page.path)["cleaning"]
    assert shown["names"] == NAMES and page.n_events == 3
    # residual: |position - prediction| in mm on the mesh (cm units: 10 mm a unit), NaN (null) where missing
    expected = np.repeat(0.1 * (np.arange(6) + 1)[None], N_FRAMES, axis=0)
    expected[7, 2] = np.nan
    np.testing.assert_allclose(page.loo_residual_mm, expected, atol=1e-9)
    assert shown["residual"][7][2] is None and shown["residual"][0][5] == pytest.approx(0.6)
    np.testing.assert_allclose(shown["markerRms"], 0.1 * (np.arange(6) + 1), atol=1e-6)
    # repaired: a swap repairs both of its markers, a spike and a gap their own
    assert shown["repaired"] == [[[12, 16]], [[4, 9]], [[4, 9]], [[20, 21]], [], []]
    assert page.repaired.sum() == 5 + 6 + 6 + 2
    # events keep the known fields only
    assert "ignored" not in shown["events"][1] and shown["events"][1]["expected_error_mm"] == 0.4
    # one face value a GLB vertex, within the markers' values
    from facedrive.export.gltf import read_glb

    face = np.array([np.nan if v is None else v for v in shown["face"]])
    assert len(face) == len(read_glb(glb).positions)
    assert np.nanmin(face) >= 0.1 - 1e-6 and np.nanmax(face) <= 0.6 + 1e-6


def test_a_cleaning_needs_the_take_and_the_predictions(tmp_path):
    inputs = cleaned_take(tmp_path, NAMES)
    with pytest.raises(FaceDriveError, match="cleaning: shown on the take"):
        write_review_page(tmp_path / "page.html", inputs["glb"], cleaning=report(NAMES))
    with pytest.raises(FaceDriveError, match="cleaning: shown on the take"):
        write_review_page(tmp_path / "page.html", inputs["glb"], take=inputs["take"], marker_map=inputs["marker_map"],
                          prepare=inputs["prepare"], cleaning=report(NAMES))
    assert not (tmp_path / "page.html").exists()


@pytest.mark.parametrize("event, message", [
    ({"marker": "m1", "kind": "teleport", "start": 0, "end": 1}, "unknown kind 'teleport'"),
    ({"marker": "nobody", "kind": "spike", "start": 0, "end": 1}, "marker 'nobody' is not a marker of the map"),
    ({"marker": "m1", "kind": "swap", "start": 0, "end": 1, "partner": "x"}, "partner 'x' is not a marker"),
    ({"marker": "m1", "kind": "spike", "start": 5, "end": 30}, r"frames 5..30 are not in the take's 0..29"),
    ({"marker": "m1", "kind": "spike", "start": 3, "end": 2}, "frames 3..2"),
    ({"marker": "m1", "kind": "spike", "start": 1.5, "end": 2}, "start must be a frame number"),
    ({"marker": "m1", "kind": "spike", "start": True, "end": 2}, "start must be a frame number, got 'True'"),
    ({"marker": "m1", "kind": "spike", "start": 0, "end": 2, "size_mm": "big"}, "size_mm must be a number"),
    ({"marker": 3, "kind": "spike", "start": 0, "end": 2}, "marker must be text"),
    ({"kind": "spike", "start": 0, "end": 2}, "has no marker"),
    ("spike", "is not an object"),
])
def test_a_report_that_does_not_fit_the_take_is_refused_naming_it(event, message):
    with pytest.raises(FaceDriveError, match=f"--cleaning r.json: event 0[: ].*{message}"):
        cleaning_events({"events": [event]}, NAMES, N_FRAMES, where="--cleaning r.json")


@pytest.mark.parametrize("document", [[], {"events": {}}, {"counts": {}}, None])
def test_a_document_that_is_not_a_cleaning_report_is_refused(document):
    with pytest.raises(FaceDriveError, match="r.json: expected a cleaning report"):
        cleaning_events(document, NAMES, N_FRAMES, where="r.json")


def test_the_spread_is_a_weighted_mean_of_the_markers_that_leaves_unreached_vertices_out():
    grid = quad_grid(30, 30, bump=0.0)
    markers = np.array([0, 2, 60, 62])  # a cluster in one corner: most of the grid is beyond their reach
    field = surface_spread(grid, markers, np.array([1.0, 2.0, 3.0, 4.0]))
    reached = np.isfinite(field)
    assert reached[markers].all() and 0.02 < reached.mean() < 0.5
    assert field[reached].min() >= 1.0 and field[reached].max() <= 4.0
    assert field[0] < field[2] < field[62] and field[0] < field[60]  # nearer a marker, nearer its value
    # a constant is spread as itself; a marker without a value is left out of the weights
    np.testing.assert_allclose(surface_spread(grid, markers, np.full(4, 0.7))[reached], 0.7)
    partial = surface_spread(grid, markers, np.array([1.0, np.nan, 1.0, 1.0]))
    np.testing.assert_allclose(partial[np.isfinite(partial)], 1.0)
    with pytest.raises(FaceDriveError, match="values: expected one per marker"):
        surface_spread(grid, markers, np.ones(3))


def run_page(page, profile, probe: str) -> dict:
    """The page in headless Chromium with ``probe`` (a module script's body) run once it is ready."""
    text = page.read_text(encoding="utf-8")
    script = ("<script type=\"module\">\nconst wait = () => new Promise((r) => setTimeout(r, 20));\n"
              "while (!(window.facedrive && window.facedrive.ready)) await wait();\n" + probe +
              "\nconst out = document.createElement('pre'); out.id = 'probe';\n"
              "out.textContent = JSON.stringify(result); document.body.appendChild(out);\n</script>\n</body>")
    probed = page.with_name("probed.html")
    probed.write_text(text.replace("</body>", script), encoding="utf-8")
    run = subprocess.run([CHROMIUM, *_FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=4000",
                          "--dump-dom", probed.as_uri() + "#t=0"], capture_output=True, text=True, timeout=180)
    import html

    found = re.search(r'<pre id="probe">([^<]*)</pre>', run.stdout)
    assert found, run.stdout[-2000:] + run.stderr[-2000:]
    return json.loads(html.unescape(found.group(1)))


CLICK_PROBE = """
const result = { before: window.facedrive.frame(), clicked: [], names: [], items: [] };
document.querySelectorAll('#marker option').forEach((o) => result.names.push(o.textContent));
const items = document.querySelectorAll('#events li');
items.forEach((li) => result.items.push(li.textContent));
for (const i of [1, 0]) {
  items[i].click();
  await wait();
  const state = JSON.parse(document.getElementById('report').textContent);
  result.clicked.push({ frame: window.facedrive.frame(), marker: window.facedrive.selectedMarker(),
                        repairedShown: state.repairedShown, currentEvent: state.currentEvent });
}
result.state = JSON.parse(document.getElementById('report').textContent);
"""


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
def test_clicking_an_event_shows_its_frame_and_marker_in_headless_chromium(tmp_path):
    inputs = cleaned_take(tmp_path, NAMES)
    glb = inputs.pop("glb")
    page = write_review_page(tmp_path / "page.html", glb, cleaning=report(NAMES), **inputs).path
    result = run_page(page, tmp_path / "profile", CLICK_PROBE)
    assert result["state"]["errors"] == [], result  # every script ran, the GLB and the data loaded
    assert result["before"] == 0 and result["names"] == NAMES and len(result["items"]) == 3
    # the spike at frames 20-21 of m3: one repaired sample drawn there; then the swap of m1 and m2 at frame 4: two
    assert result["clicked"] == [{"frame": 20, "marker": "m3", "repairedShown": 1, "currentEvent": 1},
                                 {"frame": 4, "marker": "m1", "repairedShown": 2, "currentEvent": 0}]
    assert result["state"]["faceColoured"] > 0


@pytest.fixture(scope="module")
def short_take(tmp_path_factory):
    """The sample data with a 90-frame take, a 12 mm spike in it, cleaned (report) and animated."""
    from facedrive.cli import main
    from facedrive.motion import read_take
    from facedrive.sampledata import write_sample_data

    folder = tmp_path_factory.mktemp("view-clean")
    sample = write_sample_data(folder / "sample")
    take = read_take(sample["take.c3d"]).select(frames=slice(0, 90))
    positions = take.positions.copy()
    positions[60, 10] += 12.0
    write_take(folder / "take.npz", Take(positions, take.marker_names, take.frame_rate, units=take.units,
                                         up_axis=take.up_axis))
    common = ["--map", str(sample["marker-map.json"]), "--neutral-frames", "0:30"]
    assert main(["clean", str(sample["neutral.obj"]), str(folder / "take.npz"), *common, "-o", str(folder / "clean.npz"),
                 "--report", str(folder / "report.json")]) == 0
    assert main(["animate", str(sample["neutral.obj"]), str(folder / "take.npz"), *common, "--clean",
                 "-o", str(folder / "take.glb"), "--quiet"]) == 0
    return folder, sample, common


def test_view_shows_the_cleaning_of_a_report_and_of_clean_alike(short_take, capsys):
    from facedrive.cli import main

    folder, sample, common = short_take
    report_events = json.loads((folder / "report.json").read_text())["events"]
    assert ("spike", 60) in [(e["kind"], e["start"]) for e in report_events]
    assert main(["view", str(folder / "take.glb"), "--take", str(folder / "clean.npz"), *common,
                 "--cleaning", str(folder / "report.json"), "-o", str(folder / "report.html"), "--quiet"]) == 0
    assert main(["view", str(folder / "take.glb"), "--take", str(folder / "take.npz"), *common, "--clean",
                 "-o", str(folder / "clean.html")]) == 0
    assert "cleaning: " in capsys.readouterr().err
    from_report, cleaned = _data(folder / "report.html")["cleaning"], _data(folder / "clean.html")["cleaning"]
    assert [e["marker"] for e in from_report["events"]] == [e["marker"] for e in report_events]
    # --clean cleans on the GLB's mesh (cm, quantized): the same spike found, the same markers shown
    assert ("spike", 60, "lm_jaw_10") in [(e["kind"], e["start"], e["marker"]) for e in cleaned["events"]]
    assert cleaned["names"] == from_report["names"]
    j = cleaned["names"].index("lm_jaw_10")
    assert cleaned["repaired"][j] == from_report["repaired"][j]
    # the repaired spike leaves no large leave-one-out residual at its frame (the take shown is the cleaned one)
    assert cleaned["residual"][60][j] < 3 * cleaned["markerRms"][j]


@pytest.mark.parametrize("report_text, message", [
    ('{"events": [{"marker": "nobody", "kind": "spike", "start": 1, "end": 1}]}',
     "event 0: marker 'nobody' is not a marker of the map"),
    ("[1, 2", "--cleaning"),
])
def test_view_refuses_a_report_that_does_not_fit_with_one_line(short_take, tmp_path, capsys, report_text, message):
    from facedrive.cli import main

    folder, sample, common = short_take
    (tmp_path / "r.json").write_text(report_text)
    code = main(["view", str(folder / "take.glb"), "--take", str(folder / "clean.npz"), *common, "--cleaning",
                 str(tmp_path / "r.json"), "-o", str(tmp_path / "page.html"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "page.html").exists()


def test_view_cleaning_needs_a_take(tmp_path, capsys):
    from facedrive.cli import main

    glb = cleaned_take(tmp_path, NAMES)["glb"]
    assert main(["view", str(glb), "--clean", "-o", str(tmp_path / "p.html")]) == 2
    assert "--clean: shows the cleaning of a take; give --take and --map" in capsys.readouterr().err


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
def test_a_cleaning_without_events_shows_the_least_trusted_marker_and_says_so(tmp_path):
    inputs = cleaned_take(tmp_path, NAMES)
    glb = inputs.pop("glb")
    page = write_review_page(tmp_path / "page.html", glb, cleaning={"events": []}, **inputs).path
    result = run_page(page, tmp_path / "profile", "const result = { state: JSON.parse(document.getElementById("
                                                  "'report').textContent), scale: document.getElementById("
                                                  "'faceScale').textContent };")
    assert result["state"]["errors"] == [] and result["state"]["eventItems"] == 0
    assert result["state"]["selectedMarker"] == "m5"  # the largest leave-one-out RMS (0.6 mm)
    assert result["scale"].startswith("no cleaning events; face: leave-one-out RMS from 0.")
