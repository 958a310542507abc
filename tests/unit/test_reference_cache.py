"""The reference cache: round trip, keys that follow every input, atomic and corrupt entries."""

from __future__ import annotations

import numpy as np

from robmrag.evaluate.reference_cache import (
    ROW_FIELDS,
    CachedReference,
    ReferenceCache,
    context_key,
    entry_key,
)


def _obs(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 255, (8, 8, 3), dtype=np.uint8), rng.random((8, 8)) > 0.5


def test_an_entry_round_trips_with_its_image_and_row_fields(tmp_path) -> None:
    cache = ReferenceCache(tmp_path)
    img = np.arange(8 * 8 * 3, dtype=np.uint8).reshape(8, 8, 3)
    info = {"reference_id": "sim-1", "refined_view": 2, "imd_best": 0.5,
            "refine_parts_ms": {"render": 1.5}, "not_a_row_field": 1}
    c = CachedReference("sim-1", (3.0, 4.5), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), img, info)
    assert cache.get("ab" * 16) is None and cache.misses == 1
    cache.put("ab" * 16, c)
    got = cache.get("ab" * 16)
    assert got is not None and cache.hits == 1
    assert (got.reference_id, got.contact_px, got.up, got.fwd) == (
        "sim-1", (3.0, 4.5), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
    assert np.array_equal(got.image, img)
    assert got.info == {k: v for k, v in info.items() if k in ROW_FIELDS}
    assert not list(tmp_path.rglob("*.tmp.npz"))  # written through a temporary file + rename


def test_no_reference_and_no_refined_image_round_trip(tmp_path) -> None:
    cache = ReferenceCache(tmp_path)
    cache.put("cd" * 16, CachedReference(None, info={"priority": 0}))
    got = cache.get("cd" * 16)
    assert got is not None and got.reference_id is None and got.image is None
    assert got.contact_px is None and got.info == {"priority": 0}


def test_a_corrupt_entry_is_a_miss(tmp_path) -> None:
    cache = ReferenceCache(tmp_path)
    path = tmp_path / "ef" / ("ef" * 16 + ".npz")
    path.parent.mkdir(parents=True)
    path.write_bytes(b"cut short by a crash")
    assert cache.get("ef" * 16) is None and cache.misses == 1


def test_the_key_follows_the_settings_the_code_and_the_observation() -> None:
    rgb, mask = _obs()
    ctx = context_key({"retrieval": {"top_n": 5}}, ("evaluate",))
    key = entry_key(ctx, "open the door", rgb, mask)
    assert key == entry_key(ctx, "open the door", rgb.copy(), mask.copy())
    assert key != entry_key(context_key({"retrieval": {"top_n": 3}}, ("evaluate",)),
                            "open the door", rgb, mask)
    assert context_key({"a": 1}, ("evaluate",)) != context_key({"a": 1}, ("evaluate", "sim"))
    assert key != entry_key(ctx, "open the drawer", rgb, mask)
    rgb2 = rgb.copy()
    rgb2[0, 0, 0] ^= 1
    assert key != entry_key(ctx, "open the door", rgb2, mask)
    assert key != entry_key(ctx, "open the door", rgb, ~mask)
