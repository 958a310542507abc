"""Tests of robmrag.generate.answer: formats, the tolerant parser and number spans."""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import pytest

from robmrag.generate import (
    ParseResult,
    format_answer,
    format_answer_binned,
    mask_numbers,
    number_spans,
    parse_answer,
)
from robmrag.sim.types import PoseAction

H = W = 336


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _random_action(rng: np.random.Generator, h: int, w: int) -> PoseAction:
    up = _unit(rng.normal(size=3))
    f = rng.normal(size=3)
    f = _unit(f - f.dot(up) * up)
    r, c = rng.uniform(0, h - 1), rng.uniform(0, w - 1)
    return PoseAction((float(r), float(c)), tuple(up.tolist()), tuple(f.tolist()))


def _angle(a, b) -> float:
    return float(math.acos(np.clip(np.dot(_unit(a), _unit(b)), -1.0, 1.0)))


def _check_action(a: PoseAction, h: int, w: int) -> None:
    u, f = np.array(a.up_cam), np.array(a.forward_cam)
    assert abs(np.linalg.norm(u) - 1) < 1e-9 and abs(np.linalg.norm(f) - 1) < 1e-9
    assert abs(u.dot(f)) < 1e-9
    assert 0 <= a.contact_px[0] <= h - 1 and 0 <= a.contact_px[1] <= w - 1


# ------------------------------------------------------------------------------------------
# Formatting
# ------------------------------------------------------------------------------------------


def test_format_answer_canonical_text():
    a = PoseAction((0.65 * H, 0.52 * W), (1.0, 0.0, 0.0), (0.0, 0.0, 2.0))
    assert format_answer(a, H, W) == (
        "Contact point is (0.65, 0.52), gripper up direction is [1.00, 0.00, 0.00], "
        "gripper forward direction is [0.00, 0.00, 1.00]."
    )


def test_format_answer_no_negative_zero():
    a = PoseAction((10.0, 10.0), (1.0, -1e-6, 0.0), (0.0, -1e-6, 1.0))
    assert "-0.00" not in format_answer(a, H, W)


def test_format_answer_binned_text():
    a = PoseAction((0.60 * H, 0.45 * W), (0.8, -0.4, 0.7), (0.0, 0.87, 0.5))
    up = _unit([0.8, -0.4, 0.7])
    fwd = np.array([0.0, 0.87, 0.5])
    fwd = _unit(fwd - fwd.dot(up) * up)
    toks = lambda v: ",".join(" ".join(str(int(round(x * 10)))) for x in v)  # noqa: E731
    assert format_answer_binned(a, H, W) == (
        f"The contact point is (6 0,4 5), the gripper up direction is [{toks(up)}], "
        f"the gripper forward direction is [{toks(fwd)}]."
    )


def test_format_rejects_bad_action():
    with pytest.raises(ValueError):
        format_answer(PoseAction((1.0, 1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)), H, W)
    with pytest.raises(ValueError):
        format_answer_binned(PoseAction((1.0, 1.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0)), H, W)
    with pytest.raises(ValueError):
        format_answer(PoseAction((1.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)), 0, W)


# ------------------------------------------------------------------------------------------
# Round trips
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("h,w", [(336, 336), (240, 320)])
def test_round_trip_canonical(h: int, w: int):
    rng = np.random.default_rng(1234)
    for _ in range(300):
        a = _random_action(rng, h, w)
        res = parse_answer(format_answer(a, h, w), h, w)
        assert res.ok, res.error
        assert res.format == "canonical"
        b = res.action
        assert b is not None
        _check_action(b, h, w)
        assert abs(b.contact_px[0] - a.contact_px[0]) <= 0.005 * h + 1e-6
        assert abs(b.contact_px[1] - a.contact_px[1]) <= 0.005 * w + 1e-6
        assert _angle(b.up_cam, a.up_cam) < 0.02
        assert _angle(b.forward_cam, a.forward_cam) < 0.04


@pytest.mark.parametrize("h,w", [(336, 336), (240, 320)])
def test_round_trip_binned(h: int, w: int):
    rng = np.random.default_rng(99)
    for _ in range(300):
        a = _random_action(rng, h, w)
        text = format_answer_binned(a, h, w)
        res = parse_answer(text, h, w)
        assert res.ok, (text, res.error)
        b = res.action
        assert b is not None
        _check_action(b, h, w)
        # Point bins are 1/100 of the image; direction bins 0.1 per component.
        assert abs(b.contact_px[0] - a.contact_px[0]) <= 0.005 * h + 1e-6
        assert abs(b.contact_px[1] - a.contact_px[1]) <= 0.005 * w + 1e-6
        assert _angle(b.up_cam, a.up_cam) < 0.1
        assert _angle(b.forward_cam, a.forward_cam) < 0.2
        # Bins below 10 have no spaced digits, so "(5,7)" must still read as binned.
        assert res.format == "binned", text


def test_parse_is_idempotent_through_format():
    rng = np.random.default_rng(7)
    for _ in range(50):
        a = _random_action(rng, H, W)
        b = parse_answer(format_answer(a, H, W), H, W).action
        assert b is not None
        c = parse_answer(format_answer(b, H, W), H, W).action
        assert c is not None
        assert np.allclose(b.contact_px, c.contact_px, atol=0.005 * H)
        assert _angle(b.up_cam, c.up_cam) < 0.02


# ------------------------------------------------------------------------------------------
# A battery of real-looking and malformed answers
# ------------------------------------------------------------------------------------------

CANON = (
    "Contact point is (0.65, 0.52), gripper up direction is [0.75, -0.43, 0.68], "
    "gripper forward direction is [-0.27, 0.71, 0.60]."
)
P_CANON = (0.65 * H, 0.52 * W)
U_CANON = (0.75, -0.43, 0.68)
F_CANON = (-0.27, 0.71, 0.60)
# What the parser makes of F_CANON: orthogonalised against U_CANON (Gram-Schmidt).
F_CANON_GS = tuple((_unit(F_CANON) - _unit(F_CANON).dot(_unit(U_CANON)) * _unit(U_CANON)).tolist())

# (id, text, expected format, expected (row, col) px or None, up or None, forward or None)
OK_CASES = [
    ("canonical", CANON, "canonical", P_CANON, U_CANON, F_CANON_GS),
    (
        "prose_around",
        "Sure! Looking at the drawer handle in the first image and the reference, I would "
        "grasp here.\n" + CANON + "\nThis should let the robot pull the drawer open.",
        "normalized",
        P_CANON,
        U_CANON,
        F_CANON_GS,
    ),
    (
        "markdown_lines",
        "### Output\n**Grasp Point**: Contact point is (0.41, 0.37)\n"
        "**Gripper Up Direction**: Gripper up direction is [0.10, -0.20, 0.97]\n"
        "**Gripper Forward Direction**: Gripper forward direction is [0.00, 1.00, 0.20]",
        "normalized",
        (0.41 * H, 0.37 * W),
        (0.10, -0.20, 0.97),
        None,
    ),
    (
        "code_fence_json",
        '```json\n{"contact_point": [0.40, 0.50],\n "gripper_forward_direction": [0, 1, 0],\n'
        ' "gripper_up_direction": [1, 0, 0]}\n```',
        "normalized",
        (0.40 * H, 0.50 * W),
        (1, 0, 0),
        (0, 1, 0),
    ),
    (
        "forward_before_up",
        "Contact point is (0.2, 0.3). Gripper forward direction is [0, 0, 1], and the gripper "
        "up direction is [1, 0, 0].",
        "normalized",
        (0.2 * H, 0.3 * W),
        (1, 0, 0),
        (0, 0, 1),
    ),
    (
        "pixels_float",
        "Contact point is (218.4, 174.7), gripper up direction is [0.75, -0.43, 0.68], "
        "gripper forward direction is [-0.27, 0.71, 0.60].",
        "pixels",
        (218.4, 174.7),
        U_CANON,
        F_CANON_GS,
    ),
    (
        "one_coordinate_above_one_means_pixels",
        "Contact point is (0.5, 120), gripper up direction is [1, 0, 0], gripper forward "
        "direction is [0, 1, 0].",
        "pixels",
        (0.5, 120.0),
        (1, 0, 0),
        (0, 1, 0),
    ),
    (
        "manipllm",
        "The contact point is (125, 169),  the gripper up direction is [47, 1, 10] the gripper "
        "forward direction is [-1, -25, -43]",
        "manipllm",
        (125.0, 169.0),
        (47, 1, 10),
        None,
    ),
    (
        "binned_released",
        "The contact point is (6 0,4 5), the gripper up direction is [8,- 4,7], the gripper "
        "forward direction is [- 3,7,6].",
        "binned",
        (0.60 * H, 0.45 * W),
        (8, -4, 7),
        None,
    ),
    (
        "binned_mlm_layout",
        "Contact point: (6 0, 4 5); Up direction: [8, - 4, 7]; Forward direction: [- 3, 7, 6].",
        "binned",
        (0.60 * H, 0.45 * W),
        (8, -4, 7),
        None,
    ),
    (
        "binned_single_digits_compact",
        "The contact point is (5,3), the gripper up direction is [1 0,0,0], the gripper "
        "forward direction is [0,1 0,0].",
        "binned",
        (0.05 * H, 0.03 * W),
        (1, 0, 0),
        (0, 1, 0),
    ),
    (
        "unicode_minus",
        "Contact point is (0.65, 0.52), gripper up direction is [0.75, \u22120.43, 0.68], "
        "gripper forward direction is [\u22120.27, 0.71, 0.60].",
        "canonical",
        P_CANON,
        U_CANON,
        F_CANON_GS,
    ),
    (
        "space_after_sign",
        "Contact point is (0.65, 0.52), gripper up direction is [0.75, - 0.43, 0.68], "
        "gripper forward direction is [- 0.27, 0.71, 0.60].",
        "normalized",
        P_CANON,
        U_CANON,
        F_CANON_GS,
    ),
    (
        "x_equals_y_equals",
        "Grasp point: x=0.30, y=0.60\nUp direction: x=0, y=0, z=1\nForward direction: [1, 0, 0]",
        "normalized",
        (0.30 * H, 0.60 * W),
        (0, 0, 1),
        (1, 0, 0),
    ),
    (
        "row_col_keys",
        "Contact point (row=120, col=200); up [0, 0, 1]; forward [1, 0, 0]",
        "pixels",
        (120.0, 200.0),
        (0, 0, 1),
        (1, 0, 0),
    ),
    (
        "col_row_keys_swapped",
        "Contact point: col: 200, row: 120. Up direction [0, 0, 1], forward direction [1, 0, 0]",
        "pixels",
        (120.0, 200.0),
        (0, 0, 1),
        (1, 0, 0),
    ),
    (
        "numpy_style_vectors",
        "Contact point is (0.5, 0.5)\nup: [0.75 -0.43 0.68]\nforward: [-0.27 0.71 0.60]",
        "normalized",
        (0.5 * H, 0.5 * W),
        U_CANON,
        F_CANON_GS,
    ),
    (
        "unlabelled_order_up_then_forward",
        "(0.5, 0.25) [0, 0, 1] [1, 0, 0]",
        "normalized",
        (0.5 * H, 0.25 * W),
        (0, 0, 1),
        (1, 0, 0),
    ),
    (
        "pick_up_prose_is_not_a_label",
        "To pick up the handle, grasp at (0.3, 0.4); the approach direction is [1, 0, 0] and "
        "the forward direction is [0, 0, 1].",
        "normalized",
        (0.3 * H, 0.4 * W),
        (1, 0, 0),
        (0, 0, 1),
    ),
    (
        "bare_numbers_after_labels",
        "1. Contact point: 0.65, 0.52\n2. Gripper up direction: 1, 0, 0\n"
        "3. Gripper forward direction: 0, 1, 0",
        "normalized",
        P_CANON,
        (1, 0, 0),
        (0, 1, 0),
    ),
    (
        "echoed_template_placeholders",
        "Grasp Point: Contact point is (x, y)\nGripper Up Direction: Gripper up direction is "
        "[x, y, z]\nOutput: Contact point is (0.3, 0.3), gripper up direction is [0, 0, 1], "
        "gripper forward direction is [0, 1, 0].",
        "normalized",
        (0.3 * H, 0.3 * W),
        (0, 0, 1),
        (0, 1, 0),
    ),
    (
        "normalised_one_is_last_pixel",
        "Contact point is (1.00, 0.00), gripper up direction is [1, 0, 0], gripper forward "
        "direction is [0, 1, 0].",
        "canonical",
        (H - 1.0, 0.0),
        (1, 0, 0),
        (0, 1, 0),
    ),
    (
        "trailing_commas_and_fullwidth",
        "Contact point is \uff080.5\uff0c0.5\uff09, gripper up direction is [0.0, 0.0, 1.0,], "
        "gripper forward direction is [1.0, 0.0, 0.0,].",
        "normalized",
        (0.5 * H, 0.5 * W),
        (0, 0, 1),
        (1, 0, 0),
    ),
    (
        "forward_not_orthogonal_is_orthogonalised",
        "Contact point is (0.5, 0.5), gripper up direction is [0, 0, 1], gripper forward "
        "direction is [1, 0, 1].",
        "canonical",
        (0.5 * H, 0.5 * W),
        (0, 0, 1),
        (1, 0, 0),
    ),
    (
        "coordinate_system_prose",
        "1. Grasp Point (normalized pixel coordinates): Contact point is (0.45, 0.55)\n"
        "2. Gripper Up Direction in the camera coordinate system: [0, 0, 1]\n"
        "3. Gripper Forward Direction in camera coordinates: [0, 1, 0]",
        "normalized",
        (0.45 * H, 0.55 * W),
        (0, 0, 1),
        (0, 1, 0),
    ),
    (
        "nested_json_keys",
        '{"grasp_point": {"x": 0.25, "y": 0.75}, "gripper_up_direction": [0, -1, 0], '
        '"gripper_forward_direction": [0, 0, 1]}',
        "normalized",
        (0.25 * H, 0.75 * W),
        (0, -1, 0),
        (0, 0, 1),
    ),
    (
        "unnormalised_directions",
        "Contact point is (0.1, 0.9), gripper up direction is [0, 3, 0], gripper forward "
        "direction is [0, 0, -7].",
        "canonical",
        (0.1 * H, 0.9 * W),
        (0, 1, 0),
        (0, 0, -1),
    ),
]

# (id, text, substring expected in error)
FAIL_CASES = [
    ("empty", "", "empty answer"),
    ("whitespace", "  \n ", "empty answer"),
    ("refusal", "I cannot determine the grasp point from this image.", "no numbers"),
    (
        "missing_forward",
        "Contact point is (0.5, 0.5), gripper up direction is [0, 0, 1].",
        "no forward direction found (found 1 3-vector)",
    ),
    (
        "missing_point",
        "Gripper up direction is [0, 0, 1], gripper forward direction is [1, 0, 0].",
        "no contact point found",
    ),
    (
        "zero_up",
        "Contact point is (0.5, 0.5), gripper up direction is [0, 0, 0], gripper forward "
        "direction is [1, 0, 0].",
        "up direction is the zero vector",
    ),
    (
        "zero_forward_bins",
        "The contact point is (125, 169),  the gripper up direction is [47, 1, 10] the gripper "
        "forward direction is [0, 0, 0]",
        "forward direction is the zero vector",
    ),
    (
        "parallel",
        "Contact point is (0.5, 0.5), gripper up direction is [0, 0, 1], gripper forward "
        "direction is [0, 0, -2].",
        "parallel",
    ),
    (
        "nan_component",
        "Contact point is (0.5, 0.5), gripper up direction is [nan, 0, 1], gripper forward "
        "direction is [1, 0, 0].",
        "non-finite",
    ),
    (
        "nan_point",
        "Contact point is (NaN, 0.5), gripper up direction is [0, 0, 1], gripper forward "
        "direction is [1, 0, 0].",
        "not finite",
    ),
    (
        "pixels_out_of_image",
        "Contact point is (400, 20), gripper up direction is [0, 0, 1], gripper forward "
        "direction is [1, 0, 0].",
        "outside the 336x336 image",
    ),
    (
        "pixels_at_height_out_of_image",
        "Contact point is (336, 20), gripper up direction is [0, 0, 1], gripper forward "
        "direction is [1, 0, 0].",
        "outside",
    ),
    (
        "negative_normalised",
        "Contact point is (-0.10, 0.50), gripper up direction is [0, 0, 1], gripper forward "
        "direction is [1, 0, 0].",
        "outside",
    ),
    (
        "binned_out_of_image",
        "The contact point is (1 2 0,5 0), the gripper up direction is [8,- 4,7], the gripper "
        "forward direction is [- 3,7,6].",
        "outside",
    ),
    (
        "three_d_point",
        "Contact point is (0.5, 0.4, 0.3), gripper up direction is [0, 0, 1], gripper forward "
        "direction is [1, 0, 0].",
        "contact point has 3 numbers, expected 2",
    ),
    (
        "four_component_direction",
        "Contact point is (0.5, 0.4), gripper up direction is [0.1, 0.2, 0.3, 0.9], gripper "
        "forward direction is [1, 0, 0].",
        "up direction has 4 numbers, expected 3",
    ),
    (
        "masked_value",
        "The contact point is (6 0,4 5), the gripper up direction is [8,<mask>,7], the gripper "
        "forward direction is [- 3,7,6].",
        "up direction has a non-numeric component '<mask>'",
    ),
    (
        "placeholders_only",
        "Contact point is (x, y), gripper up direction is [x, y, z], gripper forward direction "
        "is [x, y, z].",
        "no numbers",
    ),
    (
        "truncated_generation",
        "Contact point is (0.65, 0.52), gripper up direction is [0.75, -0.43, 0.68], gripper "
        "forward direction is [-0.27, 0.7",
        "no forward direction found",
    ),
]


@pytest.mark.parametrize(
    "text,fmt,point,up,fwd", [c[1:] for c in OK_CASES], ids=[c[0] for c in OK_CASES]
)
def test_battery_ok(text, fmt, point, up, fwd):
    res = parse_answer(text, H, W)
    assert isinstance(res, ParseResult)
    assert res.ok, res.error
    assert res.error is None
    assert res.format == fmt
    a = res.action
    assert a is not None
    _check_action(a, H, W)
    if point is not None:
        assert np.allclose(a.contact_px, point, atol=1e-6)
    if up is not None:
        assert np.allclose(a.up_cam, _unit(up), atol=1e-9)
    if fwd is not None:
        assert np.allclose(a.forward_cam, _unit(fwd), atol=1e-9)


@pytest.mark.parametrize("text,err", [c[1:] for c in FAIL_CASES], ids=[c[0] for c in FAIL_CASES])
def test_battery_fail(text, err):
    res = parse_answer(text, H, W)
    assert not res.ok
    assert res.action is None
    assert res.error is not None and err in res.error, res.error


OK_BY_ID = {c[0]: c[1] for c in OK_CASES}


def test_battery_size():
    assert len(OK_CASES) + len(FAIL_CASES) >= 25


def test_none_answer_is_a_failure():
    res = parse_answer(None, H, W)
    assert not res.ok and res.error == "empty answer" and res.format == "unknown"


def test_manipllm_bins_are_scale_free():
    res = parse_answer(OK_BY_ID["manipllm"], H, W)
    a = res.action
    assert a is not None
    f = np.array([-1.0, -25.0, -43.0])
    u = _unit([47, 1, 10])
    assert np.allclose(a.forward_cam, _unit(f - f.dot(u) * u))


def test_pick_first_or_last():
    text = (
        "Example: Contact point is (0.65, 0.52), gripper up direction is [1, 0, 0], gripper "
        "forward direction is [0, 1, 0].\nMy answer: Contact point is (0.30, 0.40), gripper up "
        "direction is [0, 0, 1], gripper forward direction is [1, 0, 0]."
    )
    first = parse_answer(text, H, W)
    last = parse_answer(text, H, W, pick="last")
    assert first.action is not None and last.action is not None
    assert np.allclose(first.action.contact_px, P_CANON)
    assert np.allclose(first.action.up_cam, (1, 0, 0))
    assert np.allclose(last.action.contact_px, (0.30 * H, 0.40 * W))
    assert np.allclose(last.action.up_cam, (0, 0, 1))
    assert any("candidates" in n for n in first.notes)


def test_point_scale_override():
    text = "The contact point is (50,25), the gripper up direction is [1,0,0], the gripper "
    text += "forward direction is [0,1,0]."
    assert parse_answer(text, H, W).format == "binned"  # compact integers: binned guess
    px = parse_answer(text, H, W, point_scale="pixels")
    assert px.action is not None and np.allclose(px.action.contact_px, (50, 25))
    with pytest.raises(ValueError):
        parse_answer(text, H, W, point_scale="percent")  # type: ignore[arg-type]


def test_non_square_image_normalisation():
    text = "Contact point is (0.5, 0.25), gripper up direction is [1, 0, 0], gripper forward "
    text += "direction is [0, 1, 0]."
    a = parse_answer(text, 240, 320).action
    assert a is not None and np.allclose(a.contact_px, (120, 80))


def test_clipping_is_noted():
    res = parse_answer(OK_BY_ID["normalised_one_is_last_pixel"], H, W)
    assert res.ok and any("clipped" in n for n in res.notes)


def test_garbage_never_raises():
    rng = np.random.default_rng(0)
    alphabet = list("()[]{},;.-+ 0123456789\u2212 xyz=:updirectionforwardcontactpoint\n")
    for _ in range(400):
        n = int(rng.integers(0, 120))
        text = "".join(rng.choice(alphabet, size=n))
        res = parse_answer(text, H, W)
        assert isinstance(res, ParseResult)
        assert res.ok == (res.action is not None) == (res.error is None)
        if res.ok:
            _check_action(res.action, H, W)


# ------------------------------------------------------------------------------------------
# Number spans
# ------------------------------------------------------------------------------------------


def _assert_spans_cover_numbers(text: str, expected: list[float]) -> None:
    spans = number_spans(text)
    vals = [float(re.sub(r"\s", "", text[s:e]).replace("\u2212", "-")) for s, e in spans]
    assert vals == pytest.approx(expected)
    # Nothing outside the spans is a digit.
    outside = "".join(ch for i, ch in enumerate(text) if not any(s <= i < e for s, e in spans))
    assert not re.search(r"\d", outside)
    # Spans are ordered and disjoint, and start/end on a sign or a digit.
    for (_s0, e0), (s1, _) in zip(spans, spans[1:], strict=False):
        assert e0 <= s1
    for s, e in spans:
        assert re.match(r"[-+\u2212\d.]", text[s]) and text[e - 1].isdigit()


def test_number_spans_canonical():
    _assert_spans_cover_numbers(CANON, [0.65, 0.52, *U_CANON, *F_CANON])


def test_number_spans_binned():
    text = OK_BY_ID["binned_released"]
    _assert_spans_cover_numbers(text, [60, 45, 8, -4, 7, -3, 7, 6])
    assert [text[s:e] for s, e in number_spans(text)][:4] == ["6 0", "4 5", "8", "- 4"]


def test_number_spans_manipllm_and_unicode():
    _assert_spans_cover_numbers(OK_BY_ID["manipllm"], [125, 169, 47, 1, 10, -1, -25, -43])
    _assert_spans_cover_numbers("up [\u22120.5, 1 0, 0]", [-0.5, 10, 0])


def test_number_spans_random_binned():
    rng = np.random.default_rng(5)
    for _ in range(100):
        a = _random_action(rng, H, W)
        text = format_answer_binned(a, H, W)
        spans = number_spans(text)
        assert len(spans) == 8
        _assert_spans_cover_numbers(text, [float(re.sub(r"\s", "", text[s:e])) for s, e in spans])


def test_number_spans_ignores_words_with_digits():
    assert number_spans("Qwen2-VL says (0.5, 0.3)") == [(15, 18), (20, 23)]
    assert number_spans("6 0", merge_spaced_digits=False) == [(0, 1), (2, 3)]


def test_mask_numbers():
    text = OK_BY_ID["binned_released"]
    masked = mask_numbers(text, 3, seed=0)
    assert masked.count("<mask>") == 3
    assert len(number_spans(masked)) == 5
    assert mask_numbers(text, 3, seed=0) == masked
    assert mask_numbers(text, 100, seed=1).count("<mask>") == 8
    assert not parse_answer(masked, H, W).ok


# ------------------------------------------------------------------------------------------
# Package hygiene
# ------------------------------------------------------------------------------------------


def test_package_import_is_light():
    code = (
        "import sys, robmrag.generate; "
        "bad = [m for m in ('torch', 'transformers') if m in sys.modules]; "
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
