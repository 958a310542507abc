"""2D pull arrows: projecting a 3D pull into the image, and drawing hand-drawn-looking sketches.

The paper annotates real and Internet cases with arrows on the contact frame ("2D grasp
sketches"); :func:`draw_arrow_sketch` draws one: a slightly wobbly stroke from the contact pixel
along the 2D pull direction, an open arrowhead and a dot at the contact, with a light halo so it
reads on any background. The wobble comes from the caller's generator (deterministic).
"""

from __future__ import annotations

import math

import numpy as np

from robmrag.sim.camera import backproject, project


def projected_arrow(contact_px: tuple[int, int], depth: float, K: np.ndarray,
                    direction_cam: np.ndarray) -> tuple[tuple[float, float], float]:
    """The image direction of a 3D direction leaving the contact point, and its foreshortening.

    Args:
        contact_px: (row, col) of the contact.
        depth: Depth at the contact (metres along camera x).
        K: Pinhole intrinsics.
        direction_cam: The 3D direction (camera frame: x forward, y left, z up), e.g. the pull
            ``-d_u``.

    Returns:
        ``((d_row, d_col) unit, ratio)``: ``ratio`` in [0, 1] is the projected length of a short
        segment along the direction over the length it would have if it were parallel to the
        image plane (0: pointing straight at or away from the camera). ``(0, 0)`` direction and
        ratio 0 if it does not project.
    """
    r, c = contact_px
    p = backproject(r, c, depth, K)
    d = np.asarray(direction_cam, dtype=np.float64)
    d = d / max(np.linalg.norm(d), 1e-12)
    eps = 0.01 * float(depth)
    r0, c0 = project(p, K)
    r1, c1 = project(p + eps * d, K)
    dr, dc = float(r1 - r0), float(c1 - c0)
    n = math.hypot(dr, dc)
    if not math.isfinite(n) or n < 1e-9:
        return (0.0, 0.0), 0.0
    full = eps * K[0, 0] / float(depth)
    return (dr / n, dc / n), float(min(1.0, n / full))


def _wobbly(p0: np.ndarray, p1: np.ndarray, rng: np.random.Generator, amp: float,
            n: int = 14) -> list[tuple[float, float]]:
    """Points along p0 -> p1 with a smooth perpendicular wobble of amplitude ``amp`` pixels."""
    d = p1 - p0
    length = float(np.linalg.norm(d))
    if length < 1e-6:
        return [tuple(p0), tuple(p1)]
    perp = np.array([-d[1], d[0]]) / length
    t = np.linspace(0.0, 1.0, n)
    ph1, ph2 = rng.uniform(0, 2 * math.pi, size=2)
    k1, k2 = rng.uniform(1.0, 2.0), rng.uniform(2.5, 4.0)
    off = amp * (0.7 * np.sin(2 * math.pi * k1 * t + ph1) + 0.3 * np.sin(2 * math.pi * k2 * t + ph2))
    off *= np.sin(math.pi * t) ** 0.5  # pinned at both ends
    pts = p0[None] + t[:, None] * d[None] + off[:, None] * perp[None]
    return [(float(x), float(y)) for x, y in pts]


def draw_arrow_sketch(rgb: np.ndarray, contact_px: tuple[float, float],
                      direction: tuple[float, float], length_px: float,
                      rng: np.random.Generator, color: tuple[int, int, int] = (230, 30, 30),
                      width: float = 3.0) -> np.ndarray:
    """Draw a hand-drawn-looking arrow from the contact pixel along a 2D direction.

    Args:
        rgb: HxWx3 uint8 image (not modified).
        contact_px: (row, col) start of the arrow.
        direction: Unit (d_row, d_col).
        length_px: Arrow length in pixels.
        rng: Randomness of the wobble.
        color: Stroke colour.
        width: Stroke width in pixels.

    Returns:
        A new HxWx3 uint8 image with the sketch.
    """
    from PIL import Image, ImageDraw

    s = 3  # supersampling, for smooth strokes
    h, w = rgb.shape[:2]
    im = Image.fromarray(np.ascontiguousarray(rgb[..., :3])).resize((w * s, h * s),
                                                                     Image.Resampling.NEAREST)
    dr = ImageDraw.Draw(im)
    # (x, y) = (col, row), pixel centres at +0.5
    p0 = np.array([contact_px[1] + 0.5, contact_px[0] + 0.5]) * s
    d = np.array([direction[1], direction[0]], dtype=np.float64)
    d = d / max(np.linalg.norm(d), 1e-12)
    p1 = p0 + d * length_px * s
    shaft = _wobbly(p0, p1, rng, amp=1.2 * s)
    head_len = max(7.0, 0.28 * length_px) * s
    heads = []
    for sign in (1.0, -1.0):
        ang = math.radians(28.0 + rng.uniform(-5, 5)) * sign
        rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        tip = p1 - rot @ d * head_len
        heads.append(_wobbly(p1, tip, rng, amp=0.5 * s, n=6))
    halo = (255, 255, 255)
    for strokes, col, wd in (((shaft, *heads), halo, width + 2.5), ((shaft, *heads), color, width)):
        for line in strokes:
            dr.line(line, fill=col, width=int(round(wd * s)), joint="curve")
    rad = (width + 1.5) * s
    dr.ellipse([p0[0] - rad - s, p0[1] - rad - s, p0[0] + rad + s, p0[1] + rad + s], fill=halo)
    dr.ellipse([p0[0] - rad, p0[1] - rad, p0[0] + rad, p0[1] + rad], fill=color)
    out = im.resize((w, h), Image.Resampling.LANCZOS)
    return np.asarray(out, dtype=np.uint8).copy()
