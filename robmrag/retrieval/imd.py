"""Instance Matching Distance (IMD), the geometric level of the cascade.

The paper's equation::

    IMD(F_obs, F_ref, M_obs) = sum_{p in M_obs} || F_obs(p) - NN(F_obs(p), F_ref) ||_2

``F`` are dense feature maps (unit L2 norm at every cell, see :mod:`robmrag.encoders.dense`),
``M_obs`` the observed instance mask on the feature grid and ``NN`` the nearest neighbour among
the reference's cells. Here the reference's cells are those of *its* instance mask (simulation
records store one; 2D-only records use :func:`foreground_cells`), so background texture of the
reference cannot lower the distance. With unit features ``||a - b|| = sqrt(2 - 2 a.b)``, so the
nearest neighbour is the cell of highest cosine and every term lies in ``[0, 2]``.

``reduce="sum"`` is the equation as printed; ``reduce="mean"`` (the project's default) divides by
``|M_obs|``, which leaves the ranking of one query's candidates unchanged and makes a threshold
independent of the object's size in the image.

Properties (tested): ``IMD(x, x) = 0 <= IMD(x, y)``; cells outside either mask never matter.
"""

from __future__ import annotations

import numpy as np


def masked_cells(feats: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """The ``(m, C)`` float32 unit feature vectors of the cells of ``mask``.

    Args:
        feats: ``(C, h, w)`` dense features.
        mask: ``(h, w)`` bool grid mask, or ``None`` for every cell. An empty mask also gives
            every cell (an object too small for the grid still has to be matched).

    Returns:
        The selected cells' features, re-normalised (stored features may be float16).
    """
    f = np.asarray(feats, dtype=np.float32)
    c = f.shape[0]
    flat = f.reshape(c, -1).T
    if mask is not None:
        m = np.asarray(mask, dtype=bool).ravel()
        if m.shape[0] != flat.shape[0]:
            raise ValueError(f"mask of {m.shape[0]} cells for a {f.shape[1]}x{f.shape[2]} grid")
        if m.any():
            flat = flat[m]
    n = np.linalg.norm(flat, axis=1, keepdims=True)
    return np.ascontiguousarray(flat / np.maximum(n, 1e-12))


def nn_distances(query: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Nearest-neighbour L2 distance of each query cell among the reference cells.

    Args:
        query: ``(m, C)`` unit vectors.
        ref: ``(n, C)`` unit vectors.

    Returns:
        ``(m,)`` distances in ``[0, 2]``.
    """
    if len(ref) == 0 or len(query) == 0:
        return np.full(len(query), 2.0, dtype=np.float32)
    best = (query @ ref.T).max(axis=1)
    return np.sqrt(np.clip(2.0 - 2.0 * best, 0.0, 4.0)).astype(np.float32)


def instance_matching_distance(query: np.ndarray, ref: np.ndarray,
                               reduce: str = "mean") -> float:
    """IMD of the observed instance (query cells) against a reference's cells.

    Args:
        query: ``(m, C)`` unit vectors of the observation's masked cells (:func:`masked_cells`).
        ref: ``(n, C)`` unit vectors of the reference's masked cells.
        reduce: ``mean`` or ``sum`` (the paper's form) over the query cells.

    Returns:
        The distance (``mean``: in ``[0, 2]``).
    """
    d = nn_distances(query, ref)
    if reduce == "sum":
        return float(d.sum())
    if reduce == "mean":
        return float(d.mean()) if len(d) else 2.0
    raise ValueError(f"reduce: expected 'mean' or 'sum', got {reduce!r}")


def foreground_cells(rgb: np.ndarray, grid: tuple[int, int], threshold: float = 40.0,
                     min_fraction: float = 0.02, max_fraction: float = 0.95) -> np.ndarray | None:
    """Estimate a 2D-only image's foreground on the feature grid (no instance mask stored).

    A cell is foreground when its mean colour is further than ``threshold`` (RGB L2, 0-441) from
    the median colour of the image's one-cell border. Suits the stand-ins' plain backgrounds; on a
    cluttered real image the estimate may be poor, and when it covers less than ``min_fraction``
    or more than ``max_fraction`` of the cells ``None`` (the whole image) is returned.

    Args:
        rgb: ``(H, W, 3)`` uint8.
        grid: ``(h, w)`` of the feature map.
        threshold: Colour distance from the border colour.
        min_fraction: Smallest plausible foreground share.
        max_fraction: Largest plausible foreground share.

    Returns:
        ``(h, w)`` bool, or ``None`` to use the whole image.
    """
    import torch

    t = torch.from_numpy(np.asarray(rgb, dtype=np.float32)).permute(2, 0, 1)[None]
    cells = torch.nn.functional.adaptive_avg_pool2d(t, grid)[0].permute(1, 2, 0).numpy()
    border = np.concatenate([cells[0], cells[-1], cells[1:-1, 0], cells[1:-1, -1]])
    bg = np.median(border, axis=0)
    fg = np.linalg.norm(cells - bg, axis=2) > threshold
    frac = float(fg.mean())
    if frac < min_fraction or frac > max_fraction:
        return None
    return fg
