"""robmrag.assets.similarity: the shape-parameter distance of the split report and the twin check."""

from __future__ import annotations

import math

import pytest

from robmrag.assets.procedural import generate_model
from robmrag.assets.similarity import (
    flatten_params,
    named_terms,
    nearest,
    pair_distances,
    param_distance,
    parameter_ranges,
    parameter_terms,
)


def _distance(a: dict, b: dict, *others: dict) -> float:
    fa, fb = flatten_params(a), flatten_params(b)
    return param_distance(fa, fb, parameter_ranges([fa, fb, *map(flatten_params, others)]))


def test_identical_is_zero_and_nothing_in_common_is_one() -> None:
    p = {"width": 0.5, "hinge": "left", "layout": [0.1, 0.2], "family": "x", "rescale": 1.0}
    q = {"width": 0.7, "hinge": "left", "layout": [0.1, 0.2]}
    assert _distance(p, p, q) == 0.0
    assert _distance({"a": 1.0}, {"b": "x"}) == 1.0
    assert math.isnan(_distance({"family": "x"}, {"rescale": 2.0}))  # names only: nothing to compare


def test_the_family_label_and_rescale_are_not_geometry() -> None:
    a = {"width": 0.5, "family": "round_left", "rescale": 1.0}
    b = {"width": 0.5, "family": "square_door", "rescale": 0.8}
    assert _distance(a, b) == 0.0


def test_a_list_is_one_named_parameter_whatever_its_length() -> None:
    # the jaw differs by its whole range; twelve layout entries agree
    a = {"jaw": 0.2, "layout": [0.5] * 12}
    b = {"jaw": 1.0, "layout": [0.5] * 12}
    # one of two named parameters differs fully: 1/2, where the mean over 13 entries was 1/13
    assert _distance(a, b) == pytest.approx(0.5)
    terms = parameter_terms(flatten_params(a), flatten_params(b),
                            parameter_ranges([flatten_params(a), flatten_params(b)]))
    assert len(terms) == 13 and terms["jaw"] == 1.0 and terms["layout[11]"] == 0.0
    assert named_terms(terms) == {"jaw": 1.0, "layout": 0.0}


def test_numeric_terms_are_scaled_by_the_range_and_capped() -> None:
    a, b, c = {"w": 0.0}, {"w": 0.25}, {"w": 1.0}
    assert _distance(a, b, c) == pytest.approx(0.25)  # the range over all three is 1
    fa, fb = flatten_params(a), flatten_params(c)
    assert param_distance(fa, fb, {"w": 0.5}) == 1.0  # capped at 1 when the range is narrower


def test_discrete_missing_and_length_differences_count_one_each() -> None:
    a = {"hinge": "left", "parts": ["drawer", "door"], "layout": [0.0, 0.0]}
    b = {"hinge": "right", "parts": ["drawer", "door"], "layout": [0.0, 0.0, 0.0, 0.0],
         "pedestals": 1.0}
    # hinge 1, parts 0, layout: two entries agree, two only b has -> 1/2, pedestals only b has -> 1
    assert _distance(a, b) == pytest.approx((1 + 0 + 0.5 + 1) / 4)
    assert flatten_params({"flag": True, "none": None, "d": {"x": 1}}) == {"flag": "True"}


def test_nearest_picks_the_closest_pool_instance_and_names_an_empty_pool() -> None:
    queries = {"t0": {"w": 0.1}, "t1": {"w": 0.9}, "t2": {}}
    pool = {"k0": {"w": 0.0}, "k1": {"w": 1.0}}
    near = nearest(queries, pool)
    assert near["t0"] == ("k0", pytest.approx(0.1)) and near["t1"] == ("k1", pytest.approx(0.1))
    assert near["t2"][0] is None and math.isnan(near["t2"][1])
    empty = nearest({"t0": {"w": 0.1}}, {})
    assert empty["t0"][0] is None and math.isnan(empty["t0"][1])
    assert pair_distances({"a": {"w": 0.0}, "b": {"w": 0.5}, "c": {"w": 1.0}}) == \
        pytest.approx([0.5, 1.0, 0.5])


@pytest.mark.parametrize("category, families, trait", [
    ("WashingMachine", ("round_left", "square_door"), "door_outline"),
    ("Door", ("flat_lever", "glazed_lever"), "inserts"),
    ("Table", ("drawer_row", "pedestal_drawers"), "pedestals"),
])
def test_a_family_trait_is_a_parameter(category: str, families: tuple[str, str],
                                       trait: str) -> None:
    """Families whose other parameters overlap differ in a parameter the distance reads, not only
    in their label (the label is left out of the distance)."""
    a, b = (generate_model(category, 7, family=f).params for f in families)
    assert trait in a and trait in b and a[trait] != b[trait]
    fa, fb = flatten_params(a), flatten_params(b)
    terms = named_terms(parameter_terms(fa, fb, parameter_ranges([fa, fb])))
    assert terms[trait] == 1.0
