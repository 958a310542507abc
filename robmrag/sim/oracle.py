"""The oracle (ground-truth normal) action and a naive baseline (PROTOCOL 2.4-2.5).

The oracle samples the contact pixel where the affordance map exceeds the threshold, sets
``up = -(GT normal at the pixel) + noise`` with noise ``N(mean, std)`` per component (released:
``N(-0.01, 0.01)``), renormalised, and a random Gaussian forward orthogonalised to up. Used to
freeze the test set (every sample must be solvable) and to build the simulated KB.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from robmrag.sim.affordance import PartGeometry, affordance_map, sample_contact
from robmrag.sim.types import Observation, PoseAction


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
