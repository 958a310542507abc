"""Electronics and small appliances: laptops, displays, printers, remotes, phones, mice, USB sticks,
toasters and desk lamps."""

from __future__ import annotations

import math

import numpy as np

from robmrag.assets.generators.base import (
    GAP,
    Assembly,
    ObjectModel,
    choice,
    color,
    contrast,
    front_handle,
    horizontal_labels,
    lid_on_top,
    register_generator,
    u,
)
from robmrag.assets.urdf import box, cylinder, sphere


def _buttons_on_top(
    a: Assembly,
    body: str,
    rng: np.random.Generator,
    *,
    x0: float,
    x1: float,
    y0: float,
    y1: float,
    z: float,
    n_rows: int,
    n_cols: int,
    rgba,
    size: float,
    travel: tuple[float, float] = (0.015, 0.03),
    semantic: str = "button",
    round_buttons: bool = False,
) -> None:
    """A grid of push buttons on a top surface at height ``z``.

    Buttons are prismatic along +z and rest at their lower limit, protruding ``size * 0.3`` above
    the surface: PhysX joint friction cannot hold a part against gravity along its own axis, so a
    button's stable rest is pushed in; the upper limit is the popped-out position.
    """
    sx = (x1 - x0) / (n_rows + 1) if n_rows > 1 else (x1 - x0)
    sy = (y1 - y0) / (n_cols + 1) if n_cols > 1 else (y1 - y0)
    size = min(size, sx - 2 * GAP - 0.01, sy - 2 * GAP - 0.01)
    h = max(0.025, size * 0.35)
    xs = np.linspace(x0, x1, n_rows + 2)[1:-1] if n_rows > 1 else [(x0 + x1) / 2]
    ys = np.linspace(y1, y0, n_cols + 2)[1:-1] if n_cols > 1 else [(y0 + y1) / 2]
    hl = horizontal_labels(n_cols)
    front_labels = ["front", "middle", "back"] if n_rows == 3 else (["front", "back"] if n_rows == 2 else [None])
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            if round_buttons:
                shp = cylinder(size / 2, h, (0, 0, 0), name=semantic, rgba=rgba)
            else:
                shp = box((size, size, h), (0, 0, 0), name=semantic, rgba=rgba)
            parts = [p for p in (front_labels[i] if n_rows > 1 else None, hl[j]) if p]
            pos = " ".join(parts) if parts else None
            a.part(
                body, [shp], semantic=semantic, joint_type="prismatic",
                xyz=(float(x), float(y), z + GAP + h / 2 - h * 0.7), axis=(0.0, 0.0, 1.0),
                upper=u(rng, *travel), position=pos,
            )


@register_generator("Laptop", ("ultrabook", "classic", "compact"))
def laptop(rng: np.random.Generator, family: str) -> ObjectModel:
    """Proportion families: a thin ultrabook, a classic thick-based laptop, a compact one with a
    nearly square footprint (their bands of base thickness and aspect do not overlap)."""
    W, D = {"ultrabook": (u(rng, 1.2, 1.35), u(rng, 0.75, 0.85)),
            "classic": (u(rng, 1.1, 1.3), u(rng, 0.75, 0.9)),
            "compact": (u(rng, 0.85, 1.0), u(rng, 0.65, 0.75))}[family]
    tb, tl = {"ultrabook": (u(rng, 0.018, 0.026), u(rng, 0.01, 0.014)),
              "classic": (u(rng, 0.038, 0.05), u(rng, 0.02, 0.028)),
              "compact": (u(rng, 0.028, 0.036), u(rng, 0.015, 0.02))}[family]
    rgba = color(rng, choice(rng, ["metal", "dark", "plastic"]))
    lid_rgba = rgba if rng.random() < 0.8 else color(rng, "bright")
    a = Assembly("Laptop")
    shapes = [box((D, W, tb), (0, 0, tb / 2), name="base", rgba=rgba)]
    shapes.append(box((D * 0.45, W * 0.85, 0.003), (D * 0.08, 0, tb + 0.0015), name="keyboard", rgba=contrast(rgba, 0.3), collision=False))
    shapes.append(box((D * 0.22, W * 0.3, 0.003), (-D * 0.3, 0, tb + 0.0015), name="touchpad", rgba=contrast(rgba, 0.15), collision=False))
    body = a.body(shapes, semantic="base")
    lid = [box((D, W, tl), (-D / 2, 0, tl / 2), name="lid", rgba=lid_rgba)]
    lid.append(box((D * 0.85, W * 0.9, 0.003), (-D / 2, 0, -0.0015), name="screen", rgba=(0.05, 0.05, 0.08, 1.0), collision=False))
    a.part(body, lid, semantic="lid", joint_type="revolute", xyz=(D / 2, 0, tb + GAP + 0.003), axis=(0.0, 1.0, 0.0), upper=u(rng, 1.8, 2.3))
    return a.build({"family": family, "width": W, "depth": D, "base_thickness": tb, "lid_thickness": tl})


@register_generator("Display", ("widescreen", "boxy", "ultrawide"))
def display(rng: np.random.Generator, family: str) -> ObjectModel:
    """Proportion families: a 16:9 widescreen, a boxy 4:3 screen with a thick case, an ultrawide
    (their bands of aspect ratio and thickness do not overlap)."""
    Hs = u(rng, 0.6, 0.8) if family != "ultrawide" else u(rng, 0.55, 0.62)
    W = Hs * {"widescreen": u(rng, 1.65, 1.85), "boxy": u(rng, 1.25, 1.4), "ultrawide": u(rng, 2.3, 2.5)}[family]
    ts = u(rng, 0.07, 0.1) if family == "boxy" else u(rng, 0.025, 0.05)
    neck_h = u(rng, 0.15, 0.3)
    rgba = color(rng, choice(rng, ["dark", "dark", "metal", "plastic"]))
    a = Assembly("Display")
    bd, bw = u(rng, 0.25, 0.35), u(rng, 0.3, 0.5)
    round_base = bool(rng.random() < 0.4)
    shapes = [cylinder(bd / 2 + 0.03, 0.03, (0.05, 0, 0.015), name="stand", rgba=rgba)] if round_base else [box((bd, bw, 0.03), (0.05, 0, 0.015), name="stand", rgba=rgba)]
    nx = 0.08
    shapes.append(box((0.05, 0.08, neck_h), (nx, 0, 0.03 + neck_h / 2), name="neck", rgba=rgba))
    body = a.body(shapes, semantic="stand")
    # tilt hinge at the back of the screen, low on it (like a monitor's neck bracket). The joint
    # frame leans the screen back by ``lean``: at q = 0 (the lower limit) the screen's centre of
    # mass lies behind the hinge, so gravity rests it leaned back on its tilt stop; +q (axis -y)
    # tilts its top toward the viewer, through upright to a few degrees forward -- the front face
    # pulled toward the camera tilts it up, as a person does.
    zc = 0.03 + neck_h
    lean = u(rng, 0.3, 0.45)
    sshapes = [
        box((ts, W, Hs), (-ts / 2 - 0.025 - GAP, 0, Hs * 0.45), name="screen_frame", rgba=rgba),
        box((0.003, W * 0.94, Hs * 0.9), (-ts - 0.025 - GAP - 0.0015, 0, Hs * 0.45), name="screen", rgba=(0.04, 0.05, 0.08, 1.0)),
    ]
    a.part(body, sshapes, semantic="screen", joint_type="revolute", xyz=(nx, 0, zc), rpy=(0.0, lean, 0.0), axis=(0.0, -1.0, 0.0),
           upper=round(lean + u(rng, 0.05, 0.15), 4))
    return a.build({"family": family, "width": W, "height": Hs, "thickness": ts, "neck_height": neck_h, "round_base": round_base})


@register_generator("Printer", ("tray_bar", "tray_flush", "tall_scanner"))
def printer(rng: np.random.Generator, family: str) -> ObjectModel:
    """``tray_bar``: a low printer whose paper tray has a bar pull and whose lid has a tab;
    ``tray_flush``: a flush tray and a tab-less lid; ``tall_scanner``: a tall all-in-one with a
    thick scanner lid."""
    W, D = u(rng, 0.8, 1.1), u(rng, 0.6, 0.85)
    H = u(rng, 0.5, 0.62) if family == "tall_scanner" else u(rng, 0.32, 0.45)
    rgba = color(rng, choice(rng, ["plastic", "dark", "appliance"]))
    a = Assembly("Printer")
    tray_h = u(rng, 0.04, 0.07)
    z_tray = u(rng, 0.04, 0.1)
    shapes = [
        box((D, W, H - z_tray - tray_h - 2 * GAP), (0, 0, z_tray + tray_h + 2 * GAP + (H - z_tray - tray_h - 2 * GAP) / 2), name="body", rgba=rgba),
        box((D, W, z_tray), (0, 0, z_tray / 2), name="body", rgba=rgba),
        box((D * 0.3, W, tray_h + 2 * GAP), (D * 0.35, 0, z_tray + tray_h / 2 + GAP), name="body", rgba=rgba),
        box((0.01, W * 0.25, 0.06), (-D / 2 - 0.005, -W * 0.3, H * 0.75), name="control_panel", rgba=contrast(rgba, 0.3)),
    ]
    body = a.body(shapes)
    ltab = "none" if family == "tray_flush" else "tab"
    lt = u(rng, 0.05, 0.07) if family == "tall_scanner" else u(rng, 0.025, 0.04)
    lid_on_top(a, body, x0=-D / 2, x1=D / 2, W=W - 0.02, z=H, t=lt, rgba=contrast(rgba, 0.1), upper=u(rng, 1.2, 1.6), handle=ltab)
    td = D * 0.62
    tshapes = [
        box((td, W * 0.8, tray_h * 0.5), (td / 2, 0, -tray_h * 0.2), name="tray", rgba=contrast(rgba, 0.2)),
        box((0.03, W * 0.85, tray_h), (-0.015, 0, 0), name="tray_front", rgba=contrast(rgba, 0.2)),
    ]
    tshapes += front_handle("none" if family == "tray_flush" else "bar", (-0.03, 0, 0), along="y", length=W * 0.3, rgba=contrast(rgba, 0.4), size=0.02)
    a.part(body, tshapes, semantic="tray", joint_type="prismatic", xyz=(-D / 2 - GAP, 0, z_tray + GAP + tray_h / 2), axis=(-1.0, 0.0, 0.0), upper=round(td * u(rng, 0.6, 0.85), 4))
    return a.build({"family": family, "width": W, "depth": D, "height": H, "tray_height": tray_h, "lid_thickness": lt})


@register_generator("Remote", ("long_y", "long_x", "compact"))
def remote(rng: np.random.Generator, family: str) -> ObjectModel:
    """A long TV remote lying across the view (``long_y``) or pointing at the camera (``long_x``),
    or a short, wide remote with few buttons (``compact``, lying across)."""
    if family == "compact":
        L, W, T = u(rng, 0.75, 0.95), u(rng, 0.45, 0.55), u(rng, 0.1, 0.16)
    else:
        L, W, T = u(rng, 1.1, 1.5), u(rng, 0.3, 0.42), u(rng, 0.08, 0.14)
    rgba = color(rng, choice(rng, ["dark", "plastic", "dark"]))
    brgba = color(rng, choice(rng, ["bright", "plastic", "metal"]))
    along_x = family == "long_x"
    a = Assembly("Remote")
    if along_x:
        body = a.body([box((L, W, T), (0, 0, T / 2), name="body", rgba=rgba)])
        x0, x1, y0, y1 = -L / 2 + 0.05, L * 0.2, -W / 2, W / 2
        n_rows, n_cols = int(rng.integers(1, 4)), int(rng.integers(1, 3))
    else:
        body = a.body([box((W, L, T), (0, 0, T / 2), name="body", rgba=rgba)])
        x0, x1, y0, y1 = -W / 2, W / 2, -L * 0.2, L / 2 - 0.05
        n_rows, n_cols = (1, int(rng.integers(1, 3))) if family == "compact" else (int(rng.integers(1, 3)), int(rng.integers(2, 4)))
    size = u(rng, 0.08, 0.12)
    _buttons_on_top(a, body, rng, x0=x0, x1=x1, y0=y0, y1=y1, z=T, n_rows=n_rows, n_cols=n_cols, rgba=brgba, size=size, round_buttons=bool(rng.random() < 0.5))
    return a.build({"family": family, "length": L, "width": W, "thickness": T, "buttons": [n_rows, n_cols]})


@register_generator("Phone", ("flip", "flip_button", "bar"))
def phone(rng: np.random.Generator, family: str) -> ObjectModel:
    """A flip phone (with or without a button on its lid) or a bar phone with a keypad."""
    kind = "bar" if family == "bar" else "flip"
    L, W = u(rng, 1.0, 1.4), u(rng, 0.45, 0.65)
    rgba = color(rng, choice(rng, ["dark", "metal", "bright", "plastic"]))
    a = Assembly("Phone")
    if kind == "flip":
        tb, tl = u(rng, 0.06, 0.1), u(rng, 0.05, 0.08)
        Lb = L * u(rng, 0.5, 0.55)
        body = a.body([
            box((Lb, W, tb), (-Lb / 2, 0, tb / 2), name="body", rgba=rgba),
            box((Lb * 0.6, W * 0.7, 0.003), (-Lb * 0.55, 0, tb + 0.0015), name="keypad", rgba=contrast(rgba, 0.3), collision=False),
        ])
        lid = [
            box((Lb, W, tl), (-Lb / 2, 0, tl / 2), name="lid", rgba=rgba),
            box((Lb * 0.3, W * 0.5, 0.004), (-Lb * 0.5, 0, tl + 0.002), name="outer_screen", rgba=(0.05, 0.05, 0.08, 1.0), collision=False),
        ]
        lid_link = a.part(body, lid, semantic="lid", joint_type="revolute", xyz=(0.0, 0, tb + GAP), axis=(0.0, 1.0, 0.0), upper=u(rng, 2.4, 2.9))
        if family == "flip_button":  # a button on the lid (moves with it)
            hb = 0.03
            a.part(lid_link, [box((0.1, 0.14, hb), (0, 0, 0), name="button", rgba=contrast(rgba, 0.4))], semantic="button",
                   joint_type="prismatic", xyz=(-Lb * 0.82, 0, tl + GAP + hb / 2 - hb * 0.7), axis=(0.0, 0.0, 1.0), upper=u(rng, 0.015, 0.025))
        params = {"family": family, "length": Lb * 2, "width": W, "base_thickness": tb, "lid_thickness": tl}
    else:
        T = u(rng, 0.07, 0.12)
        body = a.body([
            box((L, W, T), (0, 0, T / 2), name="body", rgba=rgba),
            box((L * 0.4, W * 0.8, 0.004), (L * 0.22, 0, T + 0.002), name="screen", rgba=(0.05, 0.05, 0.08, 1.0), collision=False),
        ])
        n_rows, n_cols = int(rng.integers(1, 4)), int(rng.integers(2, 4))
        _buttons_on_top(a, body, rng, x0=-L / 2 + 0.03, x1=-0.02, y0=-W / 2, y1=W / 2, z=T, n_rows=n_rows, n_cols=n_cols,
                        rgba=contrast(rgba, 0.35), size=min(0.12, W / (n_cols + 1.5)))
        params = {"family": family, "length": L, "width": W, "thickness": T, "buttons": [n_rows, n_cols]}
    return a.build(params)


@register_generator("Mouse", ("wheel", "no_wheel", "three_button"))
def mouse(rng: np.random.Generator, family: str) -> ObjectModel:
    """Two buttons and a scroll wheel, two buttons and no wheel, or three buttons."""
    L, W, T = u(rng, 1.0, 1.3), u(rng, 0.55, 0.75), u(rng, 0.25, 0.38)
    rgba = color(rng, choice(rng, ["dark", "plastic", "metal", "bright"]))
    brgba = rgba if rng.random() < 0.6 else contrast(rgba, 0.25)
    a = Assembly("Mouse")
    Lb = L * u(rng, 0.38, 0.45)  # button length (front part)
    shapes = [
        box((L - Lb, W, T), (Lb / 2, 0, T / 2), name="body", rgba=rgba),
        box((Lb, W, T * 0.8), (-L / 2 + Lb / 2, 0, T * 0.4), name="body", rgba=rgba),
        box((L - Lb - u(rng, 0.05, 0.2), W * u(rng, 0.6, 0.85), u(rng, 0.03, 0.07)), (Lb / 2, 0, T + 0.015), name="shell", rgba=rgba),
    ]
    body = a.body(shapes)
    ww = u(rng, 0.06, 0.09) if family != "three_button" else u(rng, 0.12, 0.16)
    bw = (W - ww - 4 * GAP) / 2
    hb = u(rng, 0.05, 0.08)
    z_b = T * 0.8 + GAP + hb / 2
    for side, sy in (("left", 1), ("right", -1)):
        a.part(body, [box((Lb - 2 * GAP, bw, hb), (0, 0, 0), name="button", rgba=brgba)], semantic="button",
               joint_type="prismatic", xyz=(-L / 2 + Lb / 2, sy * (ww / 2 + GAP + bw / 2), z_b), axis=(0.0, 0.0, 1.0),
               upper=u(rng, 0.015, 0.03), position=side)
    wr = u(rng, 0.09, 0.13)
    if family == "three_button":
        a.part(body, [box((Lb * 0.7, ww - 2 * GAP, hb), (0, 0, 0), name="button", rgba=contrast(brgba, 0.2))], semantic="button",
               joint_type="prismatic", xyz=(-L / 2 + Lb * 0.6, 0.0, z_b), axis=(0.0, 0.0, 1.0),
               upper=u(rng, 0.015, 0.03), position="middle")
    elif family == "wheel":
        a.part(body, [cylinder(wr, ww, (0, 0, 0), axis="y", name="wheel", rgba=contrast(rgba, 0.4))], semantic="wheel",
               joint_type="revolute", xyz=(-L / 2 + Lb * 0.7, 0, T * 0.8 + hb * 0.6), axis=(0.0, 1.0, 0.0), upper=round(2 * math.pi - 0.001, 3))
    return a.build({"family": family, "length": L, "width": W, "height": T, "button_length": Lb, "wheel_width": ww})


@register_generator("USB", ("pull_cap", "long_cap", "swivel"))
def usb(rng: np.random.Generator, family: str) -> ObjectModel:
    """A short ribbed cap pulled off the connector, a long smooth cap, or a swivel cover."""
    kind = "swivel" if family == "swivel" else "pull_cap"
    L, W, T = u(rng, 1.0, 1.4), u(rng, 0.35, 0.5), u(rng, 0.16, 0.24)
    rgba = color(rng, choice(rng, ["bright", "dark", "metal", "plastic"]))
    cap_rgba = rgba if rng.random() < 0.5 else color(rng, choice(rng, ["bright", "dark", "metal"]))
    # the connector points at the camera (-x): a cap slides off along the stick, so its end face
    # is the one surface a pull can take it off by, and it must face the viewer
    toward = "front"
    a = Assembly("USB")
    Lc = L * {"pull_cap": u(rng, 0.18, 0.22), "long_cap": u(rng, 0.26, 0.3), "swivel": u(rng, 0.28, 0.35)}[family]  # connector + cap length
    Lbody = L - Lc
    conn_w, conn_t = W * 0.6, T * 0.5
    if toward == "front":
        d, perp = np.array([-1.0, 0, 0]), "x"
    else:
        d, perp = np.array([0, -1.0, 0]), "y"

    def along(off: float, size_along: float, size_w: float, size_t: float, name: str, c, z: float = T / 2):
        p = d * off
        size = (size_along, size_w, size_t) if perp == "x" else (size_w, size_along, size_t)
        return box(size, (float(p[0]), float(p[1]), z), name=name, rgba=c)

    # along the stick (s = distance along d): body s in [-Lbody, 0], connector s in [0, 0.9 Lc]
    body = a.body([
        along(-Lbody / 2, Lbody, W, T, "body", rgba),
        along(-Lbody - 0.02, 0.04, W * 0.3, 0.06, "lanyard_loop", contrast(rgba, 0.2)),
        along(0.45 * Lc, 0.9 * Lc, conn_w, conn_t, "connector", (0.75, 0.75, 0.78, 1.0)),
    ])
    if kind == "pull_cap":
        # a sleeve over the connector, its open end against the body; it pulls off along the stick
        cap = [along((Lc - GAP) / 2, Lc - GAP, W * 0.96, T * 0.96, "cap", cap_rgba, z=0.0)]
        # transverse grip ribs on the cap's top (their front faces are faces a thumb, or a
        # suction cup, pushes the cap off by)
        n_rib = int(rng.integers(2, 4)) if family == "pull_cap" else 0
        rh, rd = u(rng, 0.025, 0.035), 0.03
        for k in range(n_rib):
            s_rib = Lc * (0.85 - 0.55 * k / max(n_rib - 1, 1))
            cap.append(along(s_rib, rd, W * 0.9, rh, "cap", contrast(cap_rgba, 0.12), z=T * 0.48 + rh / 2))
        j0 = d * GAP
        a.part(body, cap, semantic="cap", joint_type="prismatic", xyz=(float(j0[0]), float(j0[1]), T / 2),
               axis=tuple(float(v) for v in d), upper=round(Lc * u(rng, 1.1, 1.4), 4))
    else:
        # a swivel cover: a metal plate over the top, pivoting about a vertical pin mid-body
        plate_t = 0.025
        Lp = Lc + Lbody / 2
        cover = [
            along(Lp / 2 - 0.05, Lp + 0.1, W * 0.9, plate_t, "cap", cap_rgba, z=0.0),
            cylinder(0.04, plate_t + 0.01, (0, 0, 0.005), name="pin", rgba=contrast(cap_rgba, 0.2)),
        ]
        j0 = d * (-Lbody / 2)
        a.part(body, cover, semantic="cap", joint_type="revolute", xyz=(float(j0[0]), float(j0[1]), T + GAP + plate_t / 2),
               axis=(0.0, 0.0, 1.0), upper=u(rng, 2.6, 3.14))
    return a.build({"family": family, "length": L, "width": W, "thickness": T, "cap_length": Lc})


@register_generator("Toaster", ("lever_knob", "lever_only", "wide_lever_knob"))
def toaster(rng: np.random.Generator, family: str) -> ObjectModel:
    """A two-slice toaster with a lever and a browning knob, one with a lever only, or a wide
    four-slice toaster (two rows of slots) with a lever and a knob."""
    W = u(rng, 0.95, 1.1) if family == "wide_lever_knob" else u(rng, 0.65, 0.85)
    D, H = u(rng, 0.4, 0.6), u(rng, 0.5, 0.7)
    rgba = color(rng, choice(rng, ["metal", "appliance", "bright", "dark"]))
    a = Assembly("Toaster")
    ns = 2 if family == "wide_lever_knob" else 1
    shapes = [box((D, W, H), (0, 0, H / 2), name="body", rgba=rgba)]
    for k in range(ns):
        for j in range(2 if rng.random() < 0.3 else 1):
            shapes.append(box((D * 0.7, 0.05, 0.004), (0, (W * 0.6) * ((k + 0.5) / ns - 0.5) * (1 if j == 0 else -1), H + 0.002), name="slot", rgba=(0.05, 0.05, 0.05, 1.0), collision=False))
    slot_h = H * u(rng, 0.45, 0.6)
    ys = W * u(rng, 0.2, 0.35) * choice(rng, [1, -1])
    shapes.append(box((0.006, 0.03, slot_h), (-D / 2 - 0.003, ys, H * 0.5), name="lever_slot", rgba=(0.05, 0.05, 0.05, 1.0), collision=False))
    body = a.body(shapes)
    # the lever handle sticks well out of the front face (a thin stem in the slot, a flat paddle
    # in front of it), so that a finger -- or a suction cup -- reaches its top face clear of the body
    lw, lh, ld = u(rng, 0.12, 0.18), u(rng, 0.035, 0.05), u(rng, 0.15, 0.19)
    lever = [box((ld * 0.45, 0.028, lh * 0.8), (-ld * 0.225, 0, 0), name="slider", rgba=contrast(rgba, 0.4)),
             box((ld * 0.55, lw, lh), (-ld * 0.725, 0, 0), name="slider", rgba=contrast(rgba, 0.4))]
    z0 = H * 0.5 - slot_h / 2 + lh / 2
    # the lever slides up its slot; it rests at the bottom of the slot (the lower limit) under gravity
    a.part(body, lever, semantic="slider", joint_type="prismatic", xyz=(-D / 2 - 0.006 - GAP, ys, z0), axis=(0.0, 0.0, 1.0),
           upper=round(slot_h - lh, 4))
    if family != "lever_only":
        kr = u(rng, 0.04, 0.06)
        knob = [cylinder(kr, 0.05, (-0.025, 0, 0), axis="x", name="knob", rgba=contrast(rgba, 0.3)),
                box((0.02, 0.012, kr * 1.6), (-0.055, 0, 0), name="knob", rgba=contrast(rgba, 0.5))]
        a.part(body, knob, semantic="knob", joint_type="revolute", xyz=(-D / 2 - GAP, -ys, H * u(rng, 0.3, 0.5)), axis=(-1.0, 0.0, 0.0), upper=u(rng, 1.5, 4.5))
    return a.build({"family": family, "width": W, "depth": D, "height": H, "slots": ns, "slot_height": slot_h})


@register_generator("Lamp", ("short_arm", "long_arm", "big_shade"))
def lamp(rng: np.random.Generator, family: str) -> ObjectModel:
    """Proportion families: a short arm, a long arm, or a mid-length arm under a large shade
    (their bands of arm length and shade size do not overlap)."""
    rgba = color(rng, choice(rng, ["metal", "dark", "bright", "plastic"]))
    shade_rgba = rgba if rng.random() < 0.5 else color(rng, choice(rng, ["bright", "appliance"]))
    a = Assembly("Lamp")
    br, bh = u(rng, 0.15, 0.25), u(rng, 0.04, 0.07)
    la = {"short_arm": u(rng, 0.5, 0.62), "long_arm": u(rng, 0.85, 1.0), "big_shade": u(rng, 0.66, 0.8)}[family]
    lh = u(rng, 0.3, 0.5)
    lean = u(rng, 0.2, 0.5)  # the arm leans forward (toward -x) at rest
    ar = 0.025
    round_base = bool(rng.random() < 0.6)
    base = [cylinder(br, bh, (0.1, 0, bh / 2), name="base", rgba=rgba)] if round_base else [box((2 * br, 2 * br, bh), (0.1, 0, bh / 2), name="base", rgba=rgba)]
    base.append(box((0.06, 0.08, 0.06), (0.1, 0, bh + 0.03), name="pivot", rgba=rgba))
    body = a.body(base, semantic="base")
    arm = [cylinder(ar, la, (0, 0, la / 2 + 0.01), name="arm", rgba=rgba)]
    # the arm's joint frame is tilted by the lean; +q tilts it back toward upright, gravity rests it on q=0
    arm_link = a.part(body, arm, semantic="arm", joint_type="revolute", xyz=(0.1, 0, bh + 0.06 + GAP), rpy=(0.0, -lean, 0.0),
                      axis=(0.0, 1.0, 0.0), upper=round(lean + u(rng, 0.2, 0.5), 4))
    sr, sl = (u(rng, 0.19, 0.24), u(rng, 0.26, 0.32)) if family == "big_shade" else (u(rng, 0.1, 0.15), u(rng, 0.15, 0.22))
    head = [
        cylinder(0.02, lh, (-lh / 2 - 0.01, 0, 0), axis="x", name="head_arm", rgba=rgba),
        cylinder(sr, sl, (-lh, 0, -sl / 2 + 0.02), name="shade", rgba=shade_rgba),
        sphere(sr * 0.5, (-lh, 0, -sl + 0.03), name="bulb", rgba=(1.0, 0.95, 0.7, 1.0)),
    ]
    # head frame world-aligned at rest: undo the lean; its weight in front of the pivot rests it on q=0
    a.part(arm_link, head, semantic="head", joint_type="revolute", xyz=(0, 0, la + 0.02 + GAP), rpy=(0.0, lean, 0.0),
           axis=(0.0, 1.0, 0.0), upper=u(rng, 0.7, 1.1))
    return a.build({"family": family, "base_radius": br, "arm_length": la, "head_length": lh, "lean": lean, "shade_radius": sr})
