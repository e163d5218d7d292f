"""No string that reaches the review page can break it (issue 17).

The class: every string that lands in the page (the GLB's file name, the title, marker
data, JSON from a take) is serialised as JSON and escaped for an HTML ``<script>``
element, and the page is filled in one placeholder pass whose replacement text is never
scanned again. Checked two ways: parsing the page the way an HTML parser ends a script
element (fast, many names), and in headless Chromium (the scripts run, the data parses and
carries the name unchanged).
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from facedrive.export import write_glb, write_review_page
from facedrive.export.review import build_page, script_json

from tests.helpers import quad_grid

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
          "--disable-background-networking", "--disable-component-update", "--disable-sync",
          "--enable-unsafe-swiftshader", "--window-size=320,320"]

# pieces that mean something to HTML, to JavaScript or to a text substitution
HOSTILE = ["x<!--<script>", "__THREE_LICENSE__", "__DATA__", "__TITLE__", "__IMPORT_MAP__", "</script>",
           "</SCRIPT >", "<!--", "-->", "]]>", "&amp;&lt;", "\"'`", "\u2028\u2029", "${alert(1)}", "\\u003c",
           "\\", "\ufeff", "é漢"]
# file names cannot hold "/" (or NUL): those reach the page as a title
FILE_NAMES = [h for h in HOSTILE if "/" not in h]


def _script_elements(page: str) -> dict[str, str]:
    """Each <script> element's text, ended where an HTML parser ends it (the first "</script", any case)."""
    found, position = {}, 0
    opening = re.compile(r"<script\b([^>]*)>", re.I)
    while (match := opening.search(page, position)) is not None:
        end = re.compile(r"</script", re.I).search(page, match.end())
        assert end is not None, "a script element never ends"
        found[match.group(1).strip()] = page[match.end():end.start()]
        position = end.end()
    return found


def _data(page: str) -> dict:
    scripts = _script_elements(page)
    assert set(scripts) == {'type="importmap"', 'type="application/json" id="facedrive-data"', 'type="module"'}
    assert "<!--" not in scripts['type="application/json" id="facedrive-data"']  # would change how the element ends
    json.loads(scripts['type="importmap"'])
    return json.loads(scripts['type="application/json" id="facedrive-data"'])


@pytest.fixture(scope="module")
def glb_bytes(tmp_path_factory):
    grid = quad_grid(4, 4)
    path = tmp_path_factory.mktemp("glb") / "a.glb"
    write_glb(path, grid, grid.vertices + np.linspace(0, 1, 4)[:, None, None] * [0, 0, 0.2], 24.0)
    return path.read_bytes()


@pytest.mark.parametrize("piece", FILE_NAMES)
def test_a_hostile_glb_name_reaches_the_page_as_data_unchanged(tmp_path, glb_bytes, piece):
    glb = tmp_path / f"take{piece}.glb"
    glb.write_bytes(glb_bytes)
    page = write_review_page(tmp_path / "page.html", glb).path.read_text(encoding="utf-8")
    data = _data(page)
    assert data["title"] == glb.name
    assert data["nFrames"] == 4
    # the title element holds the name as text, escaped once
    title = re.search(r"<title>(.*?)</title>", page, re.S).group(1)
    assert html.unescape(title) == f"{glb.name} - facedrive review"
    assert page.count("The MIT License") == 1  # the licence went only where its placeholder was


@pytest.mark.parametrize("piece", HOSTILE)
def test_a_hostile_title_reaches_the_page_as_data_unchanged(tmp_path, glb_bytes, piece):
    (tmp_path / "a.glb").write_bytes(glb_bytes)
    page = write_review_page(tmp_path / "page.html", tmp_path / "a.glb", title=f"a{piece}b").path.read_text()
    assert _data(page)["title"] == f"a{piece}b"


def test_script_json_escapes_every_character_that_matters_in_a_script_element():
    value = {"k<>&": ["<", ">", "&", "\u2028", "\u2029", "</script><!--"]}
    text = script_json(value)
    assert not set(text) & {"<", ">", "&", "\u2028", "\u2029"}
    assert json.loads(text) == value


def test_replacement_text_is_never_scanned_again():
    parts = {"IMPORT_MAP": "__DATA__", "DATA": "__TITLE__", "TITLE": "__THREE_LICENSE__", "THREE_LICENSE": "__IMPORT_MAP__"}
    page = build_page(parts)
    # each placeholder was replaced exactly once by its own part, whatever that part holds
    assert '<script type="importmap">__DATA__</script>' in page
    assert '<script type="application/json" id="facedrive-data">__TITLE__</script>' in page
    assert "<title>__THREE_LICENSE__ - facedrive review</title>" in page
    assert "<pre>__IMPORT_MAP__</pre>" in page


def _report(page, profile) -> dict:
    run = subprocess.run([CHROMIUM, *_FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=4000",
                          "--dump-dom", page.as_uri() + "#t=0.05"], capture_output=True, text=True, timeout=180)
    found = re.search(r'<pre id="report"[^>]*>([^<]*)</pre>', run.stdout)
    assert found, run.stdout[-2000:] + run.stderr[-2000:]
    return json.loads(html.unescape(found.group(1)))


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
@pytest.mark.parametrize("name, title", [("x<!--<script>__THREE_LICENSE__ __DATA__ \"q' \u2028\u2029.glb", None),
                                         ("a.glb", "</script><script>window.bad = 1</script><!-- &amp; \u2028")])
def test_the_page_runs_in_headless_chromium_whatever_the_names(tmp_path, glb_bytes, name, title):
    glb = tmp_path / name
    glb.write_bytes(glb_bytes)
    page = write_review_page(tmp_path / "page.html", glb, title=title).path
    state = _report(page, tmp_path / "profile")
    assert state["errors"] == [] and state["ready"], state  # every script ran, the GLB loaded
    assert state["title"] == (title or name)  # the data parsed, the string unchanged


# six marker names, each a piece that means something to HTML, JavaScript or the page's substitution
HOSTILE_MARKERS = ["x<!--<script>", "</SCRIPT >", "__DATA__", "\"'`&amp;", "a\u2028\u2029b", "${alert(1)}\\"]


def test_hostile_marker_names_in_a_cleaning_reach_the_page_as_data_unchanged(tmp_path):
    from tests.export.test_review_cleaning import cleaned_take, report

    inputs = cleaned_take(tmp_path, HOSTILE_MARKERS)
    glb = inputs.pop("glb")
    page = write_review_page(tmp_path / "page.html", glb, cleaning=report(HOSTILE_MARKERS), **inputs).path
    shown = _data(page.read_text(encoding="utf-8"))["cleaning"]
    assert shown["names"] == HOSTILE_MARKERS
    assert [e["marker"] for e in shown["events"]] == [HOSTILE_MARKERS[i] for i in (1, 3, 0)]
    assert shown["events"][0]["partner"] == HOSTILE_MARKERS[2]


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
def test_hostile_marker_names_are_text_in_the_marker_list_and_the_events_in_headless_chromium(tmp_path):
    from tests.export.test_review_cleaning import CLICK_PROBE, cleaned_take, report, run_page

    inputs = cleaned_take(tmp_path, HOSTILE_MARKERS)
    glb = inputs.pop("glb")
    page = write_review_page(tmp_path / "page.html", glb, cleaning=report(HOSTILE_MARKERS), **inputs).path
    result = run_page(page, tmp_path / "profile", CLICK_PROBE + "\nresult.bad = window.bad || null;")
    assert result["state"]["errors"] == [] and result["bad"] is None, result
    assert result["names"] == HOSTILE_MARKERS  # each name is an option's text, unchanged
    assert result["items"][0].startswith(f"swap {HOSTILE_MARKERS[1]} with {HOSTILE_MARKERS[2]}: frames 4-9")
    assert [c["marker"] for c in result["clicked"]] == [HOSTILE_MARKERS[3], HOSTILE_MARKERS[1]]
