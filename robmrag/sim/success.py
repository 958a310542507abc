"""Success measures of a pull (PROTOCOL 3.1-3.2, 7.5). Pure functions; no SAPIEN.

``success(delta) = (dq > delta or dq / range > rel_threshold) and direction_dot > direction_threshold``
where ``dq`` is the target joint's absolute displacement (rad or m), ``range = upper - lower`` and
``direction_dot = -up_world . unit(contact point displacement)``.

All of it is measured on the **instructed part** (the episode's target link).

Failure reasons (one per outcome, at the loosest delta), in the order they are decided:

- ``bad_action``: the action is unusable (non-finite, zero-length up, pixel outside the image);
- ``off_object``: the contact pixel is not on the object;
- ``not_movable``: the pixel is on a static link;
- ``no_contact``: the gripper never touched the part, so suction did not attach;
- ``wrong_part``: the contact was on another movable part, and the instructed part did not move
  as asked;
- ``slipped``: the cup let go (its breakaway force or torque was exceeded) and the part did not
  end up moved by more than the loosest delta (it stuck, or fell back);
- ``no_motion``: attached, but the joint moved by at most the loosest delta and half its range;
- ``wrong_direction``: it moved, but not along the intended pull direction;
- ``timeout`` / ``crashed``: set by the worker pool for an episode that ran past its time limit or
  whose worker process died;
- ``crash``: an exception inside the episode (message in ``extra``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

FAILURE_REASONS = (
    "bad_action",
    "off_object",
    "not_movable",
    "no_contact",
    "wrong_part",
    "slipped",
    "no_motion",
    "wrong_direction",
    "crash",
)


def delta_key(delta: float) -> str:
    """The key of a delta in ``EpisodeOutcome.success``: ``0.01 -> "0.01"``, ``0.1 -> "0.1"``."""
    return f"{delta:g}"


def relative_motion(dq: float, joint_range: float) -> float:
    """``dq / range`` (0 for a degenerate range), as released with ``range + 1e-8``."""
    return dq / (joint_range + 1e-8) if joint_range > 0 else 0.0


def moved(dq: float, dq_rel: float, delta: float, rel_threshold: float = 0.5) -> bool:
    """``dq > delta or dq_rel > rel_threshold``."""
    return bool(dq > delta or dq_rel > rel_threshold)


def success_by_delta(
    dq: float,
    dq_rel: float,
    direction_dot: float,
    deltas: Sequence[float],
    rel_threshold: float = 0.5,
    direction_threshold: float = 0.3,
    attached: bool = True,
) -> dict[str, bool]:
    """Success for each delta.

    Args:
        dq: Absolute target-joint displacement.
        dq_rel: ``dq / range``.
        direction_dot: ``-up_w . unit(displacement)``; ``nan`` counts as wrong direction.
        deltas: Thresholds on ``dq``.
        rel_threshold: Relative-motion threshold.
        direction_threshold: Direction agreement threshold.
        attached: Whether suction attached; without it nothing succeeds.

    Returns:
        ``{delta_key(d): bool}``.
    """
    good_dir = math.isfinite(direction_dot) and direction_dot > direction_threshold
    return {
        delta_key(d): bool(attached and good_dir and moved(dq, dq_rel, d, rel_threshold))
        for d in deltas
    }


def failure_reason(
    dq: float,
    dq_rel: float,
    direction_dot: float,
    deltas: Sequence[float],
    rel_threshold: float = 0.5,
    direction_threshold: float = 0.3,
    attached: bool = True,
    wrong_part: bool = False,
    slipped: bool = False,
) -> str | None:
    """Why the pull failed at the loosest delta (``None`` if it succeeded there).

    Only the measured reasons (``no_contact``, ``wrong_part``, ``slipped``, ``no_motion``,
    ``wrong_direction``); the rollout decides the others before any motion. ``wrong_part``: the
    contact was on another movable part; ``slipped``: the cup let go during the pull.
    """
    if not attached:
        return "no_contact"
    loose = min(deltas)
    ok = success_by_delta(dq, dq_rel, direction_dot, [loose], rel_threshold, direction_threshold,
                          attached)[delta_key(loose)]
    if ok:
        return None
    if wrong_part:
        return "wrong_part"
    if not moved(dq, dq_rel, loose, rel_threshold):
        return "slipped" if slipped else "no_motion"
    return "wrong_direction"
