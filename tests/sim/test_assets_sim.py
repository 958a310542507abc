"""Every category loads in SAPIEN 3, rests closed under gravity and moves through its range."""

from __future__ import annotations

import numpy as np
import pytest

from robmrag.assets import category_names, generate_asset

sapien = pytest.importorskip("sapien")

pytestmark = pytest.mark.sim

DT = 1 / 250
SEEDS = (0, 1)


def check_asset(info) -> dict:
    """Load ``info`` in a fresh scene and run the three checks; returns measured numbers."""
    import time

    scene = sapien.Scene()
    scene.set_timestep(DT)
    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    t0 = time.perf_counter()
    art = loader.load(str(info.urdf_path))
    load_ms = (time.perf_counter() - t0) * 1e3
    assert art is not None, f"{info.key}: SAPIEN could not load {info.urdf_path}"
    joints = art.get_active_joints()
    names = [j.name for j in joints]
    assert sorted(names) == sorted(p.joint_name for p in info.parts), info.key
    parts = {p.joint_name: p for p in info.parts}
    lower = np.array([parts[n].lower for n in names])
    upper = np.array([parts[n].upper for n in names])
    rng_ = upper - lower
    bound = 5.0 * info.bbox_diagonal

    def settle(n: int) -> None:
        for _ in range(n):
            scene.step()
        for link in art.get_links():
            p = link.entity_pose.p
            assert np.all(np.isfinite(p)) and np.abs(p).max() < bound, f"{info.key}: link {link.name} exploded at {p}"

    for j in joints:
        j.set_drive_properties(0.0, 10.0)
    # (a) open fully, then closed
    art.set_qpos(upper)
    art.set_qvel(np.zeros(len(names)))
    settle(50)
    art.set_qpos(lower)
    art.set_qvel(np.zeros(len(names)))
    # (b) the closed state is a stable rest under gravity
    settle(300)
    q = art.get_qpos()
    drift = np.abs(q - lower) / rng_
    assert drift.max() < 0.05, f"{info.key}: closed state not stable: qpos {q} vs lower {lower} (joints {names})"
    # (c) a drive target moves each joint, one at a time, through most of its range
    moved = []
    for k, j in enumerate(joints):
        art.set_qpos(lower)
        art.set_qvel(np.zeros(len(names)))
        j.set_drive_properties(1e5, 1e4)
        j.set_drive_target(float(upper[k]))
        settle(400)
        frac = (art.get_qpos()[k] - lower[k]) / rng_[k]
        moved.append(frac)
        assert frac > 0.6, f"{info.key}: joint {names[k]} ({parts[names[k]].semantic}) moved only {frac:.2f} of its range"
        j.set_drive_properties(0.0, 10.0)
        j.set_drive_target(float(lower[k]))
    return {"load_ms": load_ms, "moved": moved, "drift": float(drift.max())}


@pytest.mark.parametrize("category", category_names())
def test_category_in_sapien(category, tmp_path):
    for seed in SEEDS:
        info = generate_asset(category, f"pg{seed:04d}", seed, tmp_path / f"{seed}")
        check_asset(info)
