"""``facedrive bench`` end to end at test sizes: files, numbers that match a direct solve, the report."""

from __future__ import annotations

import csv
import re

import numpy as np
import pytest

import facedrive as fd
from facedrive.bench import BenchConfig, run_experiments
from facedrive.bench.data import child_seed
from facedrive.cli import main
from facedrive.drivers import driver_names

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

EXPECTED = {
    "beta": ["beta.csv", "beta_summary.csv", "beta.md", "beta.png", "beta_per_pair.png"],
    "selection": ["selection.csv", "selection_summary.csv", "selection.md", "selection.png", "selection_counts.png",
                  "selection_layouts.csv", "selection_layouts_summary.csv", "selection_layouts.png"],
    "extra-labels": ["extra_labels.csv", "extra_labels_summary.csv", "extra_labels.md", "extra_labels.png"],
    "compare": ["compare.csv", "compare_summary.csv", "timing.csv", "compare.md", "compare_sparse.png",
                "compare_summary.png", "timing.png", "render_sparse_pair1.png", "render_sparse_formulation.png"],
}


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    docs = tmp_path_factory.mktemp("docs")
    (docs / "img" / "results").mkdir(parents=True)
    (docs / "img" / "results" / "from_an_earlier_run.png").write_bytes(PNG_SIGNATURE)
    code = main(["bench", "all", "--tiny", "--no-progress", "-o", str(out), "--docs", "--docs-dir", str(docs)])
    return code, out, docs


def test_all_writes_every_file(tiny_run):
    code, out, docs = tiny_run
    assert code == 0
    for files in EXPECTED.values():
        for name in files:
            path = out / name
            assert path.is_file() and path.stat().st_size > 0, name
            if name.endswith(".png"):
                assert path.read_bytes()[:8] == PNG_SIGNATURE
    assert (out / "results.md").is_file() and (docs / "results.md").is_file()


def test_csv_tables_hold_finite_errors(tiny_run):
    _, out, _ = tiny_run
    beta = _rows(out / "beta.csv")
    assert {r["method"] for r in beta} == {"sslpa-lle", "sslpa-ltsa"}
    assert sorted({float(r["beta"]) for r in beta}) == [0.1, 1.0, 10.0, 100.0]
    compare = _rows(out / "compare.csv")
    methods = {r["method"] for r in compare}
    assert set(driver_names()) <= methods
    assert {"sslpa-lle (absolute)", "sslpa-ltsa (absolute)", "source (no driving)"} <= methods
    for table in ("beta.csv", "selection.csv", "extra_labels.csv", "compare.csv"):
        values = np.array([float(r["rms"]) for r in _rows(out / table)])
        assert len(values) and np.isfinite(values).all() and (values > 0).all(), table
    timing = _rows(out / "timing.csv")
    assert {r["method"] for r in timing} == methods - {"source (no driving)"}
    assert all(float(r["setup_s"]) > 0 and float(r["frame_s"]) > 0 for r in timing)


def test_numbers_match_a_direct_solve(tiny_run):
    """The bench measures what it says: its RMS equals an independent FaceDriver run."""
    from facedrive.datasets import sample_pair
    from facedrive.datasets.features import manual_plus_random
    from facedrive.datasets.resolutions import load_resolution

    _, out, _ = tiny_run
    model = load_resolution("sparse")
    pair = sample_pair(model, 0)
    markers, _ = manual_plus_random("sparse", 50, seed=child_seed(0, "compare", 0), count=30, model=model)
    for method, kw in (("sslpa-ltsa", {}), ("sslpa-lle (absolute)", {"method": "lle", "formulation": "absolute"})):
        kw.setdefault("method", "ltsa")
        direct = fd.rms(fd.FaceDriver(model.mesh(pair.source), markers, **kw).drive(pair.target[markers]), pair.target)
        row = next(r for r in _rows(out / "compare.csv") if r["method"] == method and r["pair"] == "0")
        assert float(row["rms"]) == pytest.approx(direct, rel=1e-6)
    no_driving = next(r for r in _rows(out / "compare.csv") if r["method"] == "source (no driving)")
    assert float(no_driving["rms"]) == pytest.approx(fd.rms(pair.source, pair.target), rel=1e-6)
    # a beta row is the default driver with that beta, on the beta experiment's own feature set
    markers, _ = manual_plus_random("sparse", 30, seed=child_seed(0, "beta", 0), model=model)
    direct = fd.rms(fd.FaceDriver(model.mesh(pair.source), markers, beta=100.0).drive(pair.target[markers]),
                    pair.target)
    row = next(r for r in _rows(out / "beta.csv") if r["method"] == "sslpa-ltsa" and float(r["beta"]) == 100.0)
    assert float(row["rms"]) == pytest.approx(direct, rel=1e-6)


def test_summary_is_the_mean_of_the_rows(tiny_run):
    _, out, _ = tiny_run
    rows = _rows(out / "extra_labels.csv")
    for s in _rows(out / "extra_labels_summary.csv"):
        group = [float(r["rms"]) for r in rows if (r["method"], r["n_extra"]) == (s["method"], s["n_extra"])]
        assert float(s["mean"]) == pytest.approx(np.mean(group), rel=1e-6)


def test_report_has_verdicts_tables_and_working_image_links(tiny_run):
    _, out, docs = tiny_run
    text = (out / "results.md").read_text()
    assert "## The paper's claims, checked" in text
    statuses = re.findall(r": \*\*(holds|partly holds|does not hold|not tested)\*\*", text)
    assert len(statuses) >= 7
    assert "LTS patch < LLE patch ~ Laplacian < RBF" in text
    assert "1.6630" in text and "our mean RMS (cm)" in text  # the paper's numbers beside ours
    assert "Which SSLPA configuration is best" in text
    for link in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (out / link).is_file(), link
    docs_text = (docs / "results.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", docs_text)
    assert links and all(link.startswith("img/results/") and (docs / link).is_file() for link in links)
    assert sorted(p.name for p in (docs / "img" / "results").iterdir()) == sorted(link.split("/")[-1] for link in links)


def test_runs_are_repeatable(tmp_path):
    first = run_experiments(["selection"], BenchConfig(out=tmp_path / "a", tiny=True, progress=False))
    second = run_experiments(["selection"], BenchConfig(out=tmp_path / "b", tiny=True, progress=False, seed=0))
    assert (tmp_path / "a" / "selection.csv").read_text() == (tmp_path / "b" / "selection.csv").read_text()
    assert first[0].verdicts == second[0].verdicts
    other = run_experiments(["selection"], BenchConfig(out=tmp_path / "c", tiny=True, progress=False, seed=1))
    assert other[0].tables["selection.csv"] != first[0].tables["selection.csv"]


@pytest.mark.parametrize("argv, message", [
    (["bench", "beta", "--pairs", "0"], "--pairs"),
    (["bench", "beta", "--seed", "-1"], "--seed"),
    (["bench", "beta", "--docs"], "--docs"),
])
def test_bad_arguments_exit_2_with_one_line(capsys, tmp_path, argv, message):
    code = main(argv + ["-o", str(tmp_path / "out"), "--tiny", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_output_that_is_a_file_is_refused(capsys, tmp_path):
    target = tmp_path / "taken"
    target.write_text("x")
    assert main(["bench", "beta", "--tiny", "--no-progress", "-o", str(target)]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert target.read_text() == "x"


def test_help_lists_the_experiments(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for word in ("beta", "selection", "extra-labels", "compare", "all", "--quick", "--pairs", "--seed", "-o"):
        assert word in out
    assert "--tiny" not in out


@pytest.mark.heavy
def test_quick_run_end_to_end(tmp_path, capsys):
    """The issue's CI check: ``facedrive bench all --quick`` runs through and reports every claim."""
    code = main(["bench", "all", "--quick", "--no-progress", "-o", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 0, err
    report = (tmp_path / "results.md").read_text()
    assert "## The paper's claims, checked" in report
    assert re.search(r"\| (holds|\*\*does not hold\*\*|partly holds) \|", report)
    for files in EXPECTED.values():
        for name in files:
            if name.startswith("compare_sparse") or name.startswith("render_sparse"):
                continue  # --quick compares on the dense face, --tiny on the sparse one
            assert (tmp_path / name).is_file(), name
