"""The held-out layout comparison: the split keeps mirror pairs together and every number is a real drive."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.bench import BenchConfig
from facedrive.bench.layouts import _ict_head, run_layouts, split_expressions
from facedrive.datasets import load_face_model


def test_split_keeps_left_right_pairs_on_one_side():
    names = load_face_model().expression_names
    train, test = split_expressions(names, seed=3)
    assert sorted(train.tolist() + test.tolist()) == list(range(len(names)))
    held = {names[i] for i in test}
    for name in names:
        if name.endswith("_L"):
            assert (name in held) == (name[:-2] + "_R" in held), name
    assert 0.25 < len(test) / len(names) < 0.45
    assert not np.array_equal(test, split_expressions(names, seed=4)[1])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    config = BenchConfig(out=tmp_path_factory.mktemp("layouts"), tiny=True, progress=False)
    return config, run_layouts(config)


def test_rows_are_real_drives(tiny):
    """The planned layout's number is what planning and driving that test face give directly."""
    config, result = tiny
    head = _ict_head("sparse", None, 1, config.seed)
    row = next(r for r in result["rows"] if r["layout"] == "planned" and r["driver"] == "sslpa-ltsa")
    plan = fd.plan_markers(fd.Mesh(head.planning_source, head.mesh_faces), row["count"], training=head.training)
    source, target = head.test_pairs[row["pair"]]
    driven = fd.FaceDriver(fd.Mesh(source, head.mesh_faces), plan).drive(target[plan])
    assert np.isclose(row["rms"], fd.rms(driven, target), rtol=1e-9)
    prior = next(r for r in result["rows"] if r["layout"] == "planned" and r["driver"] == "sslpa-ltsa + prior")
    with_prior = fd.FaceDriver(fd.Mesh(source, head.mesh_faces), plan, prior=head.training).drive(target[plan])
    assert np.isclose(prior["rms"], fd.rms(with_prior, target), rtol=1e-9)


def test_summary_and_targets_come_from_the_rows(tiny):
    _, result = tiny
    rows, summary = result["rows"], result["summary"]
    random = next(s for s in summary if s["layout"] == "random" and s["driver"] == "sslpa-ltsa")
    per_draw = [np.mean([r["rms"] for r in rows if r["layout"] == "random" and r["driver"] == "sslpa-ltsa"
                         and r["draw"] == d]) for d in range(random["draws"])]
    assert np.isclose(random["mean"], np.mean(per_draw)) and np.isclose(random["best"], min(per_draw))
    planned = next(s for s in summary if s["layout"] == "planned" and s["driver"] == "sslpa-ltsa")
    target = next(t for t in result["targets"] if t["target"].startswith("planned >="))
    assert target["met"] == (1 - planned["mean"] / random["mean"] >= 0.30)
    assert "selection_layouts.png" in result["markdown"]
