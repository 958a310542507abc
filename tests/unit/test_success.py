"""The success measure and failure reasons, table-driven (no SAPIEN)."""

from __future__ import annotations

import math

import pytest

from robmrag.sim.success import delta_key, failure_reason, relative_motion, success_by_delta

DELTAS = (0.01, 0.03, 0.1)

# dq, dq_rel, direction_dot, attached -> expected success per delta, failure at the loosest delta
CASES = [
    (0.5, 0.3, 0.9, True, (True, True, True), None),
    (0.05, 0.1, 0.9, True, (True, True, False), None),
    (0.02, 0.1, 0.9, True, (True, False, False), None),
    (0.005, 0.1, 0.9, True, (False, False, False), "no_motion"),
    (0.005, 0.6, 0.9, True, (True, True, True), None),  # half the range counts as moved
    (0.5, 0.9, 0.3, True, (False, False, False), "wrong_direction"),  # strictly above 0.3
    (0.5, 0.9, -0.9, True, (False, False, False), "wrong_direction"),
    (0.5, 0.9, math.nan, True, (False, False, False), "wrong_direction"),
    (0.5, 0.9, 0.9, False, (False, False, False), "no_contact"),
    (0.01, 0.01, 0.9, True, (False, False, False), "no_motion"),  # strictly above delta
]


@pytest.mark.parametrize(("dq", "rel", "dot", "attached", "expected", "reason"), CASES)
def test_success_table(dq, rel, dot, attached, expected, reason) -> None:
    s = success_by_delta(
        dq, rel, dot, DELTAS, rel_threshold=0.5, direction_threshold=0.3, attached=attached
    )
    assert list(s) == ["0.01", "0.03", "0.1"]
    assert tuple(s.values()) == expected
    assert failure_reason(dq, rel, dot, DELTAS, attached=attached) == reason


def test_acceptance_thresholds() -> None:
    """The released data-acceptance variant: delta 0.1, direction 0.5."""
    assert success_by_delta(0.2, 0.1, 0.45, [0.1], direction_threshold=0.5) == {"0.1": False}
    assert success_by_delta(0.2, 0.1, 0.55, [0.1], direction_threshold=0.5) == {"0.1": True}


def test_keys_and_relative() -> None:
    assert [delta_key(d) for d in (0.01, 0.03, 0.1, 1.0)] == ["0.01", "0.03", "0.1", "1"]
    assert relative_motion(0.2, 0.4) == pytest.approx(0.5)
    assert relative_motion(0.2, 0.0) == 0.0
