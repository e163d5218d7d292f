"""The validation vocabulary: one integer rule everywhere, choices through one_of, constraints declared once."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from facedrive.errors import (FaceDriveError, boolean, check_fields, choice, constrained, integer, positive_int,
                              vertex_indices)


@pytest.mark.parametrize("value", [2.0, 2.5, True, np.float64(2.0), "2"])
def test_one_integer_rule_for_scalars_and_index_lists(value):
    with pytest.raises(FaceDriveError, match="k must be an integer"):
        positive_int(value, "k")
    with pytest.raises(FaceDriveError, match="markers: vertex indices must be integers"):
        vertex_indices([value], 5, "markers")
    assert positive_int(np.int32(2), "k") == 2 and vertex_indices(np.array([2], np.uint8), 5, "m").tolist() == [2]


def test_a_marker_file_with_a_float_is_refused_like_the_api(tmp_path):
    from facedrive.datasets.features import load_feature_file

    (tmp_path / "m.json").write_text("[1, 2.0]")
    with pytest.raises(FaceDriveError, match="not an integer"):
        load_feature_file(tmp_path / "m.json", 5)


def test_k_ring_patches_refuses_a_boolean_radius():
    from facedrive.mesh import Mesh
    from facedrive.patches import k_ring_patches

    mesh = Mesh(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]), np.array([[0, 1, 3, 2]]))
    with pytest.raises(FaceDriveError, match="ring radius"):
        k_ring_patches(mesh, True)
    assert len(k_ring_patches(mesh, 1).indptr) == 5  # one patch a vertex


def test_constraints_declared_next_to_their_defaults():
    @dataclass(frozen=True)
    class Options:
        units: str = constrained("cm", check=choice(("mm", "cm")))
        count: int = constrained(3, check=integer(1))
        flag: bool = constrained(False, check=boolean)

        def __post_init__(self):
            check_fields(self)

    assert Options().count == 3
    for bad, match in ((dict(units="in"), "units must be one of mm, cm"), (dict(count=2.0), "count must be an"),
                       (dict(flag=1), "flag must be True or False")):
        with pytest.raises(FaceDriveError, match=match):
            Options(**bad)
