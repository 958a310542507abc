"""The transfer generator's correspondence: a pixel lands where the same content is."""

from __future__ import annotations

import numpy as np
import pytest

from robmrag.generate.transfer import TransferGenerator, match_point


def _onehot_features(labels: np.ndarray, n: int) -> np.ndarray:
    f = np.zeros((n, *labels.shape), dtype=np.float32)
    for k in range(n):
        f[k][labels == k] = 1.0
    return f


def test_match_point_finds_the_same_feature_shifted_and_respects_the_mask() -> None:
    ref = np.zeros((24, 24), dtype=int)
    ref[4:8, 4:8] = 1          # the "handle" in the reference
    tgt = np.zeros((24, 24), dtype=int)
    tgt[14:18, 10:14] = 1      # the same handle, moved
    tgt[2:6, 18:22] = 1        # a look-alike outside the object
    mask = np.zeros((96, 96), dtype=bool)
    mask[40:90, 20:80] = True  # target instance mask (image resolution 96)
    (row, col), sim = match_point(_onehot_features(ref, 2), (23.0, 23.0), (96, 96),
                                  _onehot_features(tgt, 2), mask, match_size=48)
    assert sim == pytest.approx(1.0, abs=1e-3)
    assert 56 <= row <= 72 and 40 <= col <= 56 and mask[int(row), int(col)]
    assert match_point(_onehot_features(ref, 2), (1, 1), (96, 96), _onehot_features(tgt, 2),
                       np.zeros((96, 96), bool)) is None


def test_transfer_generator_keeps_directions_and_puts_the_contact_on_the_object() -> None:
    from robmrag.encoders import build_dense_encoder

    enc = build_dense_encoder("efficientnet-lite0")
    rng = np.random.default_rng(0)
    img = (rng.random((112, 112, 3)) * 255).astype(np.uint8)
    mask = np.zeros((112, 112), dtype=bool)
    mask[30:80, 30:80] = True
    res = TransferGenerator(enc, match_size=56).generate(img, mask, img, (50.0, 50.0),
                                                         (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    assert res.action is not None and res.error is None
    r, c = res.action.contact_px
    assert mask[int(r), int(c)] and abs(r - 50) <= 8 and abs(c - 50) <= 8
    assert res.action.up_cam == (1.0, 0.0, 0.0) and res.action.forward_cam == (0.0, 0.0, 1.0)
