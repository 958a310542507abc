"""Oracle actions (ground truth) and a naive baseline (PROTOCOL 2.4-2.5).

Two oracle strategies, registered by name in :data:`ORACLES` (``episodes.oracles`` lists those
the test set tries, in order):

- ``normal`` (released, :func:`oracle_action`): the contact pixel where the affordance map
  exceeds the threshold, ``up = -(GT normal at the pixel) + noise`` with noise ``N(mean, std)``
  per component (released: ``N(-0.01, 0.01)``), renormalised, and a random Gaussian forward
  orthogonalised to up. It also builds the simulated KB.
- ``joint`` (:func:`joint_action`): the ground-truth optimal pull: a pixel of the part facing the
  camera at its largest lever (affordance >= 0.9 on a hinged part, anywhere on a slider), pulled
  along the motion its joint gives that point when it opens (``up = -motion``).

Both are restricted to the instructed part when one is given.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from robmrag.sim.affordance import PartGeometry, affordance_map, sample_contact
from robmrag.sim.types import Observation, PoseAction

#: Pixels of a part this close to its mask's border are not used by :func:`joint_action` (their
#: depth and normals mix the part with what lies behind it).
BORDER_PX = 2


def orthogonal_forward(up: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A random unit vector orthogonal to ``up`` (Gaussian, Gram-Schmidt)."""
    while True:
        f = rng.normal(size=3)
        f -= (f @ up) * up
        n = np.linalg.norm(f)
        if n > 1e-6:
            return f / n


def oracle_action(
    obs: Observation,
    parts: Iterable[PartGeometry],
    rng: np.random.Generator,
    aff_threshold: float = 0.6,
    noise_mean: float = -0.01,
    noise_std: float = 0.01,
) -> PoseAction | None:
    """The ground-truth pull of an observation.

    Args:
        obs: The first observation of the episode.
        parts: The movable parts' joints now (``world.part_geometry`` of each movable link).
        rng: Randomness (pixel, noise, forward).
        aff_threshold: Contact pixels have affordance above this.
        noise_mean: Mean of the noise added to ``-normal``.
        noise_std: Its standard deviation.

    Returns:
        The action in the camera frame, or ``None`` if no pixel qualifies (no movable part
        visible) or the normal is missing.
    """
    px = sample_contact(affordance_map(obs, parts), rng, aff_threshold)
    if px is None:
        return None
    n = obs.normals_cam[px].astype(np.float64)
    if np.linalg.norm(n) < 0.5:
        return None
    up = -n + rng.normal(noise_mean, noise_std, size=3)
    up /= np.linalg.norm(up)
    fwd = orthogonal_forward(up, rng)
    return PoseAction(
        contact_px=(float(px[0]), float(px[1])),
        up_cam=tuple(float(x) for x in up),
        forward_cam=tuple(float(x) for x in fwd),
    )


def _eroded(mask: np.ndarray, k: int) -> np.ndarray:
    out = mask.copy()
    for _ in range(k):
        m = out
        out = m.copy()
        out[1:] &= m[:-1]
        out[:-1] &= m[1:]
        out[:, 1:] &= m[:, :-1]
        out[:, :-1] &= m[:, 1:]
    return out


def opening_motion(part: PartGeometry, point: np.ndarray) -> np.ndarray | None:
    """World unit direction in which ``point`` moves when ``part`` opens (its joint increases);
    ``None`` on a hinge's axis."""
    if part.joint_type == "prismatic":
        return np.asarray(part.axis_dir, dtype=np.float64)
    v = np.cross(part.axis_dir, np.asarray(point, dtype=np.float64) - part.axis_origin)
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else None


def joint_action(
    obs: Observation,
    parts: Iterable[PartGeometry],
    rng: np.random.Generator,
    target_link: str | None = None,
    facing: float = -0.2,
) -> PoseAction | None:
    """The ground-truth optimal pull of the instructed part (see the module docstring).

    Args:
        obs: The first observation.
        parts: The movable parts' joints now.
        rng: Randomness (pixel among the best, forward).
        target_link: Restrict to this link (``None``: the first visible part).
        facing: A pixel qualifies when its camera-frame normal's x (toward the scene) is below
            this, i.e. its surface faces the camera.

    Returns:
        The action, or ``None`` when no pixel qualifies or the part is fully open.
    """
    for part in parts:
        if target_link and part.link_name != target_link:
            continue
        mask = _eroded(obs.link_seg == part.link_index, BORDER_PX)
        mask &= obs.normals_cam[..., 0] < facing
        if not mask.any():
            continue
        aff = affordance_map(obs, [part])
        good = mask & (aff >= (0.9 if part.joint_type != "prismatic" else 0.0))
        if not good.any():
            good = mask & (aff >= np.max(aff[mask]) - 1e-6)
        rows, cols = np.nonzero(good)
        i = int(rng.integers(rows.size))
        r, c = int(rows[i]), int(cols[i])
        m = opening_motion(part, obs.points_world[r, c])
        if m is None:
            return None
        R = obs.cam2world[:3, :3]
        up = -(R.T @ m)
        up /= np.linalg.norm(up)
        fwd = orthogonal_forward(up, rng)
        return PoseAction((float(r), float(c)), tuple(float(x) for x in up),
                          tuple(float(x) for x in fwd))
    return None


OracleFn = Callable[..., "PoseAction | None"]


def _normal_oracle(obs, parts, rng, cfg, target_link=None):
    parts = [p for p in parts if not target_link or p.link_name == target_link]
    return oracle_action(obs, parts, rng, cfg.aff_threshold, cfg.normal_noise_mean,
                         cfg.normal_noise_std)


def _joint_oracle(obs, parts, rng, cfg, target_link=None):
    return joint_action(obs, parts, rng, target_link)


#: The oracle strategies by name: ``fn(obs, parts, rng, episodes_cfg, target_link)``.
ORACLES: dict[str, OracleFn] = {"normal": _normal_oracle, "joint": _joint_oracle}


def naive_action(obs: Observation, rng: np.random.Generator) -> PoseAction | None:
    """A naive baseline: a random object pixel, approach along the viewing direction.

    ``up_cam = (1, 0, 0)`` (into the scene, i.e. the pull comes towards the camera),
    ``forward_cam = (0, 0, 1)``. ``None`` if the object is not visible.
    """
    rows, cols = np.nonzero(obs.object_mask)
    if rows.size == 0:
        return None
    i = int(rng.integers(rows.size))
    return PoseAction((float(rows[i]), float(cols[i])), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
