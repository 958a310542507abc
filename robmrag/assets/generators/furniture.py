"""Furniture and large appliances: cabinets, tables, doors, safes, fridges, microwaves, ovens,
washing machines, boxes, trash cans, toilets and folding chairs."""

from __future__ import annotations

import numpy as np

from robmrag.assets.generators.base import (
    GAP,
    Assembly,
    ObjectModel,
    choice,
    color,
    contrast,
    drawer_shapes,
    front_handle,
    hollow_box,
    horizontal_labels,
    lid_on_top,
    register_generator,
    shifted,
    side_door,
    u,
    vertical_labels,
)
from robmrag.assets.urdf import box, cylinder

HANDLE_KINDS = ["bar", "bar", "knob", "none"]


def _door_upper(rng: np.random.Generator) -> float:
    return u(rng, 1.57, 2.0)  # 90-115 degrees


def _cell_grid(
    a: Assembly,
    body: str,
    rng: np.random.Generator,
    *,
    D: float,
    y0: float,
    y1: float,
    z0: float,
    z1: float,
    t: float,
    rows: list[tuple[float, str]],
    front_rgba,
    box_rgba,
    handle: str,
    handle_rgba,
    body_rgba,
    column_label: str | None,
    dividers: list,
    cover: tuple[float, float],
) -> None:
    """Fill one column (y in [y0, y1], z in [z0, z1] of the shell's front) with rows, top to bottom.

    ``rows``: (height fraction, kind) with kind ``drawer``, ``door``, ``door2`` (double door) or
    ``shelf``. Appends the horizontal divider shapes to ``dividers``.
    """
    ft = u(rng, 0.018, 0.03)  # front panel thickness
    total = sum(f for f, _ in rows)
    z_top = z1
    n_drawers = sum(1 for _, k in rows if k == "drawer")
    dlabels = iter(vertical_labels(n_drawers) if n_drawers else [])
    n_doors = sum(1 for _, k in rows if k in ("door", "door2"))
    door_labels = iter(["top", "bottom", "third", "fourth"] if n_doors > 1 else [None] * 4)
    x_front = -D / 2 - GAP
    for i, (frac, kind) in enumerate(rows):
        rh = (z1 - z0) * frac / total
        r0, r1 = z_top - rh, z_top
        z_top = r0
        if i < len(rows) - 1:
            dividers.append(box((D - t, y1 - y0, t), (-t / 2, (y0 + y1) / 2, r0), name="body", rgba=body_rgba))
        # panel covers [r0, r1] of the front with gaps
        p0 = r0 + (GAP / 2 if i < len(rows) - 1 else -t + GAP)
        p1 = r1 - (GAP / 2 if i > 0 else -t + GAP)
        q0, q1 = cover
        ph = p1 - p0
        pw = q1 - q0
        yc, zc = (q0 + q1) / 2, (p0 + p1) / 2
        if kind == "drawer":
            pos = next(dlabels)
            if column_label and pos:
                pos = f"{pos} {column_label}"
            elif column_label:
                pos = column_label
            inner_h = max(0.04, rh - 2 * t - 2 * GAP)
            inner_w = max(0.05, (y1 - y0) - 2 * GAP)
            depth = D - 2 * t - 0.02
            shapes = drawer_shapes(pw, ph, depth, ft, front_rgba, box_rgba, handle, handle_rgba, inner_w, inner_h)
            a.part(
                body,
                shapes,
                semantic="drawer",
                joint_type="prismatic",
                xyz=(x_front, yc, zc),
                axis=(-1.0, 0.0, 0.0),
                upper=round(depth * u(rng, 0.6, 0.9), 4),
                position=pos,
            )
        elif kind == "door":
            pos = next(door_labels)
            if column_label:
                pos = f"{pos} {column_label}" if pos else column_label
            side_door(
                a, body, x_front=x_front, y0=q0, y1=q1, z0=p0, z1=p1, t=ft,
                hinge=choice(rng, ["left", "right"]), rgba=front_rgba, handle=handle,
                handle_rgba=handle_rgba, upper=_door_upper(rng), position=pos,
            )
        elif kind == "door2":
            pos = next(door_labels)
            ym = yc
            for side, (a0, a1) in (("left", (ym + GAP / 2, q1)), ("right", (q0, ym - GAP / 2))):
                p = f"{pos} {side}" if pos else side
                side_door(
                    a, body, x_front=x_front, y0=a0, y1=a1, z0=p0, z1=p1, t=ft, hinge=side,
                    rgba=front_rgba, handle=handle, handle_rgba=handle_rgba,
                    upper=_door_upper(rng), position=p,
                )


@register_generator("StorageFurniture", ("drawers", "doors", "drawers_over_doors", "columns", "wardrobe", "nightstand"))
def storage_furniture(rng: np.random.Generator, family: str) -> ObjectModel:
    layout = family
    W = u(rng, 0.55, 1.1)
    D = u(rng, 0.4, 0.6)
    H = {"wardrobe": u(rng, 1.3, 1.6), "nightstand": u(rng, 0.5, 0.7)}.get(layout, u(rng, 0.6, 1.25))
    t = u(rng, 0.02, 0.035)
    plinth = choice(rng, [0.0, u(rng, 0.04, 0.1)])
    body_rgba = color(rng, choice(rng, ["wood", "appliance", "wood"]))
    front_rgba = body_rgba if rng.random() < 0.5 else color(rng, choice(rng, ["wood", "appliance", "bright"]))
    box_rgba = contrast(body_rgba, 0.15)
    handle = choice(rng, HANDLE_KINDS)
    handle_rgba = color(rng, choice(rng, ["metal", "dark"]))
    a = Assembly("StorageFurniture")
    Hb = H - plinth
    shapes = hollow_box(D, W, Hb, t, body_rgba, open_face="-x", z0=plinth)
    if plinth > 0:
        shapes.append(box((D - 0.04, W - 0.04, plinth), (0.02, 0, plinth / 2), name="plinth", rgba=contrast(body_rgba, 0.2)))
    dividers: list = []
    z0, z1 = plinth + t, H - t
    yl, yr = W / 2 - t, -W / 2 + t
    common = dict(front_rgba=front_rgba, box_rgba=box_rgba, handle=handle, handle_rgba=handle_rgba, body_rgba=body_rgba, dividers=dividers)
    if layout == "drawers":
        n = int(rng.integers(2, 6))
        rows = [(u(rng, 0.8, 1.2), "drawer") for _ in range(n)]
        columns = [(yr, yl, rows, None, (-W / 2 + GAP, W / 2 - GAP))]
    elif layout == "nightstand":
        rows = [(1.0, "drawer")] + ([(1.3, "door")] if rng.random() < 0.5 else [(1.0, "drawer")])
        columns = [(yr, yl, rows, None, (-W / 2 + GAP, W / 2 - GAP))]
    elif layout == "doors":
        rows = [(1.0, "door2" if W > 0.7 else "door")]
        columns = [(yr, yl, rows, None, (-W / 2 + GAP, W / 2 - GAP))]
    elif layout == "drawers_over_doors":
        nd = int(rng.integers(1, 4))
        rows = [(0.5, "drawer") for _ in range(nd)] + [(1.6, "door2" if W > 0.7 else "door")]
        columns = [(yr, yl, rows, None, (-W / 2 + GAP, W / 2 - GAP))]
    elif layout == "wardrobe":
        nd = int(rng.integers(0, 3))
        rows = [(3.0, "door2")] + [(0.5, "drawer") for _ in range(nd)]
        columns = [(yr, yl, rows, None, (-W / 2 + GAP, W / 2 - GAP))]
    else:  # columns: drawers beside a door
        W = max(W, 0.8)
        shapes = hollow_box(D, W, Hb, t, body_rgba, open_face="-x", z0=plinth)
        if plinth > 0:
            shapes.append(box((D - 0.04, W - 0.04, plinth), (0.02, 0, plinth / 2), name="plinth", rgba=contrast(body_rgba, 0.2)))
        yl, yr = W / 2 - t, -W / 2 + t
        split = u(rng, -0.15, 0.15) * W
        nd = int(rng.integers(2, 5))
        drawers = [(1.0, "drawer") for _ in range(nd)]
        door = [(1.0, "door")]
        left, right = (drawers, door) if rng.random() < 0.5 else (door, drawers)
        shapes.append(box((D - t, t, z1 - z0), (-t / 2, split, (z0 + z1) / 2), name="body", rgba=body_rgba))
        columns = [
            (split + t / 2, yl, left, "left", (split + GAP / 2, W / 2 - GAP)),
            (yr, split - t / 2, right, "right", (-W / 2 + GAP, split - GAP / 2)),
        ]
    body = a.body(shapes)
    for c0, c1, rows, lab, cover in columns:
        _cell_grid(a, body, rng, D=D, y0=c0, y1=c1, z0=z0, z1=z1, t=t, rows=rows, column_label=lab, cover=cover, **common)
    a.robot.link(body).add(*dividers)
    return a.build(
        {"family": family, "width": W, "depth": D, "height": H, "wall": t, "plinth": plinth, "handle": handle,
         "parts": [p.semantic for p in a.parts]}
    )


@register_generator("Table", ("drawer_row", "pedestal_drawers", "pedestal_door", "two_pedestals"))
def table(rng: np.random.Generator, family: str) -> ObjectModel:
    layout = family
    drawer_row = layout == "drawer_row"  # drawers in an apron under the top, else in pedestals
    W, D, H = u(rng, 1.0, 1.5), u(rng, 0.55, 0.8), u(rng, 0.65, 0.8)
    tt = u(rng, 0.03, 0.05)
    ov = u(rng, 0.02, 0.05)
    wood = color(rng, choice(rng, ["wood", "wood", "appliance", "dark"]))
    front_rgba = wood if rng.random() < 0.6 else color(rng, choice(rng, ["wood", "appliance"]))
    handle = choice(rng, HANDLE_KINDS)
    handle_rgba = color(rng, choice(rng, ["metal", "dark"]))
    legs_round = bool(rng.random() < 0.4)
    lw = u(rng, 0.04, 0.07)
    t = u(rng, 0.018, 0.025)
    a = Assembly("Table")
    shapes = [box((D, W, tt), (0, 0, H - tt / 2), name="tabletop", rgba=wood)]
    Ds = D - 2 * ov
    common = dict(front_rgba=front_rgba, box_rgba=contrast(wood, 0.15), handle=handle, handle_rgba=handle_rgba, body_rgba=wood)
    dividers: list = []
    cells = []  # (y0, y1, z0, z1, rows, label, cover) of shells

    def shell(yc, pw, z_lo, z_hi, rows, lab):
        shapes.extend(shifted(hollow_box(Ds, pw, z_hi - z_lo, t, wood, open_face="-x", z0=z_lo), dy=yc))
        cells.append((yc - pw / 2 + t, yc + pw / 2 - t, z_lo + t, z_hi - t, rows, lab, (yc - pw / 2 + GAP, yc + pw / 2 - GAP)))

    leg_pos = []
    if drawer_row:
        hd = u(rng, 0.12, 0.18)
        n = int(rng.integers(1, 4))
        z_lo = H - tt - hd
        shapes.append(box((Ds, W - 2 * lw - 2 * ov, t), (0, 0, z_lo + t / 2), name="apron", rgba=wood))
        wcol = (W - 2 * lw - 2 * ov) / n
        y_start = (W - 2 * lw - 2 * ov) / 2
        labels = horizontal_labels(n)
        for i in range(n):
            y1 = y_start - i * wcol
            y0 = y1 - wcol
            if i > 0:
                shapes.append(box((Ds, t, hd - t), (0, y1, z_lo + t + (hd - t) / 2 - t / 2), name="apron", rgba=wood))
            cells.append((y0 + t / 2, y1 - t / 2, z_lo + t, H - tt, [(1.0, "drawer")], labels[i], (y0 + GAP / 2, y1 - GAP / 2)))
        leg_pos = [(sx * (Ds / 2 - lw / 2), sy * (W / 2 - ov - lw / 2)) for sx in (-1, 1) for sy in (-1, 1)]
    else:
        pw = u(rng, 0.35, 0.5)
        sides = [1.0, -1.0] if layout == "two_pedestals" else [choice(rng, [1.0, -1.0])]
        for sgn in sides:
            yc = sgn * (W / 2 - ov - pw / 2)
            lab = None if len(sides) == 1 else ("left" if sgn > 0 else "right")
            if layout == "pedestal_door" or (layout == "two_pedestals" and sgn < 0 and rng.random() < 0.5):
                rows = [(0.35, "drawer"), (1.0, "door")] if rng.random() < 0.5 else [(1.0, "door")]
            else:
                rows = [(1.0, "drawer") for _ in range(int(rng.integers(2, 4)))]
            shell(yc, pw, 0.0, H - tt, rows, lab)
        if len(sides) == 1:
            ys = -sides[0] * (W / 2 - ov - lw / 2)
            leg_pos = [(sx * (Ds / 2 - lw / 2), ys) for sx in (-1, 1)]
    leg_rgba = wood if rng.random() < 0.7 else color(rng, "metal")
    for lx, ly in leg_pos:
        if legs_round:
            shapes.append(cylinder(lw / 2, H - tt, (lx, ly, (H - tt) / 2), name="leg", rgba=leg_rgba))
        else:
            shapes.append(box((lw, lw, H - tt), (lx, ly, (H - tt) / 2), name="leg", rgba=leg_rgba))
    body = a.body(shapes)
    for y0, y1, z0, z1, rows, lab, cover in cells:
        _cell_grid(a, body, rng, D=Ds, y0=y0, y1=y1, z0=z0, z1=z1, t=t, rows=rows, column_label=lab, cover=cover, dividers=dividers, **common)
    a.robot.link(body).add(*dividers)
    # where the drawers sit, which only the family draws: under the top (an apron row's height) or
    # in pedestals (their number and width)
    placement = {"apron_height": hd} if drawer_row else {"pedestal_width": pw}
    return a.build({"family": family, "width": W, "depth": D, "height": H, "handle": handle, "parts": [p.semantic for p in a.parts],
                    "pedestals": 0 if drawer_row else len(sides), **placement})


@register_generator("Safe", ("cube_knob", "tall_bar", "wide_bar"))
def safe(rng: np.random.Generator, family: str) -> ObjectModel:
    """``cube_knob``: a small cube with a knob and a keypad; ``tall_bar``: an upright safe with a
    bar handle and a shelf; ``wide_bar``: a low, wide one with a bar handle."""
    W, D, H = {"cube_knob": (u(rng, 0.5, 0.62), u(rng, 0.5, 0.62), u(rng, 0.5, 0.62)),
               "tall_bar": (u(rng, 0.5, 0.65), u(rng, 0.5, 0.65), u(rng, 0.85, 1.0)),
               "wide_bar": (u(rng, 0.75, 0.9), u(rng, 0.55, 0.75), u(rng, 0.45, 0.58))}[family]
    t = u(rng, 0.04, 0.07)
    body_rgba = color(rng, choice(rng, ["dark", "metal", "appliance"]))
    door_rgba = body_rgba if rng.random() < 0.7 else contrast(body_rgba, 0.15)
    handle = "knob" if family == "cube_knob" else "bar"
    handle_rgba = color(rng, "metal")
    a = Assembly("Safe")
    shapes = hollow_box(D, W, H, t, body_rgba, open_face="-x")
    if family == "tall_bar":
        shapes.append(box((D - 2 * t, W - 2 * t, 0.015), (0, 0, H * u(rng, 0.4, 0.6)), name="shelf", rgba=contrast(body_rgba, 0.1)))
    body = a.body(shapes)
    ft = u(rng, 0.05, 0.08)
    hinge = choice(rng, ["left", "right"])
    sgn = -1.0 if hinge == "left" else 1.0
    Wd, Hd = W - 2 * GAP, H - 2 * GAP
    dial_r = u(rng, 0.04, 0.07)
    extra = [cylinder(dial_r, 0.025, (-0.0125, sgn * Wd * 0.5, Hd * 0.12), axis="x", name="dial", rgba=contrast(door_rgba, 0.4))]
    if family == "cube_knob":
        extra.append(box((0.004, 0.08, 0.05), (-0.002, sgn * Wd * 0.5, -Hd * 0.12), name="keypad", rgba=(0.1, 0.3, 0.2, 1.0)))
    side_door(
        a, body, x_front=-D / 2 - GAP, y0=-Wd / 2, y1=Wd / 2, z0=GAP, z1=H - GAP, t=ft, hinge=hinge,
        rgba=door_rgba, handle=handle, handle_rgba=handle_rgba, upper=_door_upper(rng), extra=extra,
    )
    return a.build({"family": family, "width": W, "depth": D, "height": H, "wall": t, "door_thickness": ft, "hinge": hinge, "handle": handle})


@register_generator("Door", ("panel_knob", "flat_lever", "glazed_lever"))
def door(rng: np.random.Generator, family: str) -> ObjectModel:
    """``panel_knob``: raised panels and a knob; ``flat_lever``: a flat slab with a lever bar;
    ``glazed_lever``: a glass pane in the upper half and a lever bar."""
    Wo, Ho = u(rng, 0.6, 0.85), u(rng, 1.25, 1.55)
    fw, fd = u(rng, 0.05, 0.1), u(rng, 0.1, 0.18)
    threshold = bool(rng.random() < 0.5)
    frame_rgba = color(rng, choice(rng, ["wood", "appliance"]))
    door_rgba = color(rng, choice(rng, ["wood", "appliance", "bright"]))
    handle = "knob" if family == "panel_knob" else "bar"
    handle_rgba = color(rng, choice(rng, ["metal", "dark"]))
    a = Assembly("Door")
    tb = fw * 0.5 if threshold else 0.0
    shapes = [
        box((fd, fw, Ho + fw + tb), (0, Wo / 2 + fw / 2, (Ho + fw + tb) / 2), name="frame", rgba=frame_rgba),
        box((fd, fw, Ho + fw + tb), (0, -Wo / 2 - fw / 2, (Ho + fw + tb) / 2), name="frame", rgba=frame_rgba),
        box((fd, Wo, fw), (0, 0, tb + Ho + fw / 2), name="frame", rgba=frame_rgba),
    ]
    if threshold:
        shapes.append(box((fd, Wo, tb), (0, 0, tb / 2), name="frame", rgba=frame_rgba))
    body = a.body(shapes, semantic="frame")
    ft = u(rng, 0.035, 0.06)
    panels = []
    if family == "panel_knob":  # raised panels
        for zc in (0.25, -0.22):
            panels.append(box((0.01, (Wo - 2 * GAP) * 0.7, Ho * 0.35), (-0.005, 0, zc * Ho), name="door_panel", rgba=contrast(door_rgba, 0.08)))
    elif family == "glazed_lever":  # a glass pane in the upper half
        panels.append(box((0.006, (Wo - 2 * GAP) * 0.6, Ho * 0.38), (-0.003, 0, 0.22 * Ho), name="window", rgba=(0.55, 0.7, 0.8, 1.0)))
    hinge = choice(rng, ["left", "right"])
    sgn = -1.0 if hinge == "left" else 1.0
    panels = shifted(panels, dy=sgn * (Wo - 2 * GAP) / 2)
    side_door(
        a, body, x_front=ft / 2, y0=-Wo / 2 + GAP, y1=Wo / 2 - GAP, z0=tb + GAP, z1=tb + Ho - GAP, t=ft,
        hinge=hinge, rgba=door_rgba, handle=handle, handle_rgba=handle_rgba, upper=u(rng, 1.4, 1.9), extra=panels,
    )
    inserts = [sh.name for sh in panels]  # what the family adds to the leaf: raised panels, a pane
    return a.build({"family": family, "width": Wo, "height": Ho, "frame_width": fw, "frame_depth": fd, "hinge": hinge, "handle": handle,
                    "inserts": inserts})


#: The door layouts of a refrigerator family, top to bottom.
FRIDGE_ROWS = {
    "single": [(1.0, "door")],
    "top_freezer": [(0.38, "door"), (1.0, "door")],
    "side_by_side": [(1.0, "door2")],
    "french": [(1.0, "door2"), (0.45, "door")],
}


@register_generator("Refrigerator", tuple(FRIDGE_ROWS))
def refrigerator(rng: np.random.Generator, family: str) -> ObjectModel:
    W, D, H = u(rng, 0.55, 0.85), u(rng, 0.55, 0.7), u(rng, 1.2, 1.6)
    t = u(rng, 0.03, 0.05)
    body_rgba = color(rng, choice(rng, ["appliance", "metal", "appliance", "bright"]))
    handle = choice(rng, ["bar", "bar", "none"])
    handle_rgba = color(rng, choice(rng, ["metal", "dark"]))
    rows = FRIDGE_ROWS[family]
    feet = u(rng, 0.0, 0.05)
    a = Assembly("Refrigerator")
    shapes = hollow_box(D, W, H - feet, t, body_rgba, open_face="-x", z0=feet)
    if feet > 0:
        shapes.append(box((D - 0.1, W - 0.1, feet), (0, 0, feet / 2), name="feet", rgba=(0.15, 0.15, 0.15, 1.0)))
    for k in range(int(rng.integers(1, 4))):  # interior shelves
        shapes.append(box((D - 2 * t, W - 2 * t, 0.012), (0, 0, feet + (H - feet) * (0.25 + 0.2 * k)), name="shelf", rgba=(0.85, 0.9, 0.92, 1.0)))
    body = a.body(shapes)
    dividers: list = []
    _cell_grid(
        a, body, rng, D=D, y0=-W / 2 + t, y1=W / 2 - t, z0=feet + t, z1=H - t, t=t, rows=rows,
        front_rgba=body_rgba, box_rgba=body_rgba, handle=handle, handle_rgba=handle_rgba, body_rgba=body_rgba,
        column_label=None, dividers=dividers, cover=(-W / 2 + GAP, W / 2 - GAP),
    )
    a.robot.link(body).add(*dividers)
    return a.build({"family": family, "width": W, "depth": D, "height": H, "rows": [k for _, k in rows], "handle": handle})


@register_generator("Microwave", ("panel_right_bar", "panel_right_flush", "panel_left_bar"))
def microwave(rng: np.random.Generator, family: str) -> ObjectModel:
    """The control panel beside the door on the camera's right (the door hinged on the left) or
    on its left (hinged on the right); a bar handle or a flush, handle-less door."""
    W, D, H = u(rng, 0.75, 1.0), u(rng, 0.5, 0.65), u(rng, 0.42, 0.6)
    t = u(rng, 0.025, 0.04)
    body_rgba = color(rng, choice(rng, ["appliance", "metal", "dark"]))
    pw = u(rng, 0.16, 0.24) * W
    a = Assembly("Microwave")
    shapes = hollow_box(D, W, H, t, body_rgba, open_face="-x")
    panel_rgba = contrast(body_rgba, 0.2)
    side = 1.0 if family == "panel_left_bar" else -1.0  # +1: the panel on +y (the camera's left)
    y_split = side * (W / 2 - pw)
    yp = side * (W / 2 - pw / 2)
    shapes.append(box((D - t, t, H - 2 * t), (-t / 2, y_split, H / 2), name="body", rgba=body_rgba))
    shapes.append(box((0.02, pw - 2 * GAP, H - 2 * GAP), (-D / 2 - 0.01, yp, H / 2), name="control_panel", rgba=panel_rgba))
    for k in range(int(rng.integers(2, 6))):
        shapes.append(box((0.01, pw * 0.5, H * 0.06), (-D / 2 - 0.025, yp, H * (0.8 - 0.12 * k)), name="panel_button", rgba=contrast(panel_rgba, 0.3)))
    shapes.append(box((D - 2 * t, W - pw - 2 * t, 0.01), (0, (y_split - side * W / 2) / 2, t + 0.02), name="turntable", rgba=(0.8, 0.85, 0.85, 1.0)))
    body = a.body(shapes)
    ft = u(rng, 0.03, 0.05)
    handle = "none" if family == "panel_right_flush" else "bar"
    y0, y1 = (y_split + GAP, W / 2 - GAP) if side < 0 else (-W / 2 + GAP, y_split - GAP)
    hinge = "left" if side < 0 else "right"
    sgn = -1.0 if hinge == "left" else 1.0
    win = [box((0.004, (y1 - y0) * 0.6, (H - 2 * GAP) * 0.6), (-0.002, sgn * (y1 - y0) * 0.45, 0), name="window", rgba=(0.08, 0.08, 0.1, 1.0))]
    side_door(
        a, body, x_front=-D / 2 - GAP, y0=y0, y1=y1, z0=GAP, z1=H - GAP, t=ft, hinge=hinge,
        rgba=body_rgba, handle=handle, handle_rgba=color(rng, choice(rng, ["metal", "dark"])),
        upper=_door_upper(rng), extra=win,
    )
    return a.build({"family": family, "width": W, "depth": D, "height": H, "panel_width": pw, "hinge": hinge, "handle": handle})


@register_generator("Oven", ("range_bar", "wall_bar", "range_knobs"))
def oven(rng: np.random.Generator, family: str) -> ObjectModel:
    """``range_bar``: a free-standing range (cooktop, plinth) with a bar handle; ``wall_bar``: a
    built-in wall oven (no cooktop, no plinth) with a bar handle; ``range_knobs``: a range whose
    door has two knob pulls."""
    W, D, H = u(rng, 0.6, 0.9), u(rng, 0.55, 0.7), u(rng, 0.65, 0.95)
    t = u(rng, 0.03, 0.05)
    body_rgba = color(rng, choice(rng, ["appliance", "metal", "dark"]))
    ph = u(rng, 0.1, 0.16)
    plinth = 0.0 if family == "wall_bar" else u(rng, 0.02, 0.08)
    cooktop = family != "wall_bar"
    a = Assembly("Oven")
    Hc = H - ph - plinth
    shapes = hollow_box(D, W, Hc, t, body_rgba, open_face="-x", z0=plinth)
    shapes.append(box((D, W, ph), (0, 0, H - ph / 2), name="control_panel", rgba=contrast(body_rgba, 0.12)))
    nk = int(rng.integers(2, 6))
    for k in range(nk):
        yk = (W - 0.1) * ((k + 0.5) / nk - 0.5)
        shapes.append(cylinder(0.025, 0.03, (-D / 2 - 0.015, yk, H - ph / 2), axis="x", name="knob", rgba=contrast(body_rgba, 0.45)))
    if plinth > 0:
        shapes.append(box((D - 0.04, W, plinth), (0.02, 0, plinth / 2), name="plinth", rgba=(0.15, 0.15, 0.15, 1.0)))
    if cooktop:
        for bx in (-0.2, 0.2):
            for by in (-0.2, 0.2):
                shapes.append(cylinder(0.08, 0.01, (bx * D, by * W, H + 0.005), name="burner", rgba=(0.1, 0.1, 0.1, 1.0)))
    shapes.append(box((D - 2 * t, W - 2 * t, 0.012), (0, 0, plinth + Hc * 0.45), name="rack", rgba=(0.6, 0.6, 0.6, 1.0)))
    body = a.body(shapes)
    ft = u(rng, 0.035, 0.055)
    hd = Hc - 2 * GAP
    wd = W - 2 * GAP
    handle = "knob" if family == "range_knobs" else "bar"
    hrgba = color(rng, "metal")
    door_rgba = body_rgba if rng.random() < 0.6 else color(rng, "dark")
    dshapes = [box((ft, wd, hd), (ft / 2, 0, hd / 2), name="door", rgba=door_rgba)]
    dshapes.append(box((0.004, wd * 0.6, hd * 0.45), (-0.002, 0, hd * 0.45), name="window", rgba=(0.06, 0.06, 0.08, 1.0)))
    if handle == "bar":
        dshapes += front_handle("bar", (0, 0, hd * 0.86), along="y", length=wd * 0.7, rgba=hrgba)
    else:
        for sy in (-0.3, 0.3):
            dshapes += front_handle("knob", (0, sy * wd, hd * 0.86), along="y", length=0.05, rgba=hrgba)
    # bottom hinge on the door's front face: the door's centre of mass lies behind the hinge line,
    # so gravity holds the closed door against its lower limit
    a.part(
        body, dshapes, semantic="door", joint_type="revolute",
        xyz=(-D / 2 - GAP - ft, 0.0, plinth + GAP), axis=(0.0, -1.0, 0.0), upper=u(rng, 1.4, 1.6),
    )
    return a.build({"family": family, "width": W, "depth": D, "height": H, "panel_height": ph, "cooktop": cooktop, "handle": handle})


@register_generator("WashingMachine", ("round_left", "round_right", "square_door"))
def washing_machine(rng: np.random.Generator, family: str) -> ObjectModel:
    """A front loader whose round porthole door hinges on the camera's left or right, or one with
    a square door around a round window (hinged on either side)."""
    W, D, H = u(rng, 0.55, 0.7), u(rng, 0.55, 0.7), u(rng, 0.8, 0.95)
    body_rgba = color(rng, choice(rng, ["appliance", "appliance", "metal", "dark"]))
    ph = u(rng, 0.1, 0.15)
    a = Assembly("WashingMachine")
    shapes = [box((D, W, H), (0, 0, H / 2), name="body", rgba=body_rgba)]
    shapes.append(box((0.01, W - 0.02, ph - 0.02), (-D / 2 - 0.005, 0, H - ph / 2), name="control_panel", rgba=contrast(body_rgba, 0.1)))
    shapes.append(cylinder(0.035, 0.03, (-D / 2 - 0.015, -W * 0.3, H - ph / 2), axis="x", name="dial", rgba=contrast(body_rgba, 0.4)))
    shapes.append(box((0.012, W * 0.3, ph * 0.5), (-D / 2 - 0.006, W * 0.25, H - ph / 2), name="detergent_drawer", rgba=contrast(body_rgba, 0.2)))
    r = min(W * u(rng, 0.33, 0.4), (H - ph) * 0.4)
    zc = (H - ph) * 0.5 + u(rng, -0.03, 0.03)
    shapes.append(cylinder(r * 0.85, 0.004, (-D / 2 - 0.002, 0, zc), axis="x", name="drum", rgba=(0.2, 0.2, 0.22, 1.0)))
    body = a.body(shapes)
    ft = u(rng, 0.05, 0.08)
    outline = "square" if family == "square_door" else "round"
    hinge = {"round_left": "left", "round_right": "right"}.get(family) or choice(rng, ["left", "right"])
    sgn = -1.0 if hinge == "left" else 1.0
    ring_rgba = choice(rng, [contrast(body_rgba, 0.3), color(rng, "metal"), body_rgba])
    door = (cylinder(r, ft, (ft / 2, sgn * r, 0), axis="x", name="door", rgba=ring_rgba) if outline == "round"
            else box((ft, 2 * r, 2 * r), (ft / 2, sgn * r, 0), name="door", rgba=ring_rgba))
    dshapes = [
        door,
        cylinder(r * 0.7, 0.006, (-0.003, sgn * r, 0), axis="x", name="glass", rgba=(0.3, 0.4, 0.5, 1.0)),
        box((0.04, 0.05, r * 0.6), (-0.02, sgn * (2 * r - 0.04), 0), name="handle", rgba=contrast(ring_rgba, 0.3)),
    ]
    x_front = -D / 2 - 0.004 - GAP
    yh = -sgn * r
    a.part(
        body, dshapes, semantic="door", joint_type="revolute", xyz=(x_front - ft, yh, zc),
        axis=(0.0, 0.0, sgn), upper=_door_upper(rng),
    )
    return a.build({"family": family, "width": W, "depth": D, "height": H, "door_radius": r, "hinge": hinge,
                    "door_outline": outline})


@register_generator("Box", ("flush_lid", "overhang_tab", "chest"))
def storage_box(rng: np.random.Generator, family: str) -> ObjectModel:
    """``flush_lid``: a thin lid flush with the walls, no tab; ``overhang_tab``: an overhanging lid
    with a front tab; ``chest``: a tall wooden chest with a thick lid and a tab."""
    tall = family == "chest"
    W, D, H = u(rng, 0.55, 1.2), u(rng, 0.45, 0.85), u(rng, 0.5, 0.7) if tall else u(rng, 0.3, 0.5)
    t = u(rng, 0.02, 0.04)
    body_rgba = color(rng, "wood" if tall else choice(rng, ["wood", "bright", "plastic"]))
    lid_rgba = body_rgba if rng.random() < 0.6 else color(rng, choice(rng, ["wood", "bright", "plastic"]))
    a = Assembly("Box")
    shapes = hollow_box(D, W, H, t, body_rgba, open_face="+z")
    body = a.body(shapes)
    ov = 0.0 if family == "flush_lid" else u(rng, 0.01, 0.025)
    tab = "none" if family == "flush_lid" else "tab"
    lt = u(rng, 0.05, 0.08) if tall else u(rng, 0.025, 0.045)
    lid_on_top(
        a, body, x0=-D / 2 - ov, x1=D / 2, W=W + 2 * ov, z=H, t=lt, rgba=lid_rgba,
        upper=u(rng, 1.7, 2.2), handle=tab, handle_rgba=color(rng, "metal"),
    )
    return a.build({"family": family, "width": W, "depth": D, "height": H, "wall": t, "lid_thickness": lt, "tab": tab})


@register_generator("TrashCan", ("box_lid", "round_lid", "cabinet"))
def trash_can(rng: np.random.Generator, family: str) -> ObjectModel:
    kind = family
    W, D, H = u(rng, 0.4, 0.65), u(rng, 0.4, 0.6), u(rng, 0.6, 1.0)
    body_rgba = color(rng, choice(rng, ["metal", "plastic", "bright"]))
    lid_rgba = body_rgba if rng.random() < 0.5 else color(rng, choice(rng, ["plastic", "dark", "metal"]))
    a = Assembly("TrashCan")
    if kind == "cabinet":
        t = 0.025
        body = a.body(hollow_box(D, W, H, t, body_rgba, open_face="-x") + [cylinder(min(W, D) * 0.3, 0.01, (0, 0, H + 0.005), name="opening", rgba=(0.1, 0.1, 0.1, 1.0))])
        side_door(
            a, body, x_front=-D / 2 - GAP, y0=-W / 2 + GAP, y1=W / 2 - GAP, z0=GAP, z1=H - GAP, t=0.03,
            hinge=choice(rng, ["left", "right"]), rgba=lid_rgba, handle=choice(rng, ["bar", "knob"]),
            handle_rgba=color(rng, "metal"), upper=_door_upper(rng),
        )
    elif kind == "box_lid":
        t = 0.02
        shapes = hollow_box(D, W, H, t, body_rgba, open_face="+z")
        if rng.random() < 0.5:  # pedal (cosmetic)
            shapes.append(box((0.08, W * 0.3, 0.03), (-D / 2 - 0.04, 0, 0.04), name="pedal", rgba=color(rng, "dark")))
        body = a.body(shapes)
        lid_on_top(a, body, x0=-D / 2 - 0.01, x1=D / 2, W=W + 0.02, z=H, t=u(rng, 0.025, 0.05), rgba=lid_rgba, upper=u(rng, 1.4, 1.9), handle=choice(rng, ["tab", "none"]))
    else:
        r = min(W, D) / 2
        shapes = [cylinder(r, H, (0, 0, H / 2), name="body", rgba=body_rgba)]
        if rng.random() < 0.5:
            shapes.append(box((0.08, r * 0.6, 0.03), (-r - 0.04, 0, 0.04), name="pedal", rgba=color(rng, "dark")))
        shapes.append(box((0.06, r * 0.5, 0.06), (r + 0.03, 0, H - 0.04), name="hinge_block", rgba=contrast(body_rgba, 0.2)))
        body = a.body(shapes)
        lid_on_top(a, body, x0=-r - 0.01, x1=r + 0.01, W=2 * r + 0.02, z=H, t=u(rng, 0.03, 0.06), rgba=lid_rgba, upper=u(rng, 1.4, 1.9), shape="cylinder", handle=choice(rng, ["tab", "none"]))
    return a.build({"family": family, "width": W, "depth": D, "height": H,
                    "body": "round" if kind == "round_lid" else "box"})


@register_generator("Toilet", ("tank_round", "tank_elongated", "tankless"))
def toilet(rng: np.random.Generator, family: str) -> ObjectModel:
    """A close-coupled toilet with a round or an elongated (longer, narrower-looking) bowl, or a
    tankless one with a low back block."""
    s = u(rng, 1.1, 1.35)  # the whole toilet is designed at unit size then scaled by s
    rgba = color(rng, "ceramic", 0.02)
    seat_rgba = rgba if rng.random() < 0.6 else color(rng, choice(rng, ["plastic", "wood"]))
    r = (u(rng, 0.22, 0.25) if family == "tank_elongated" else u(rng, 0.17, 0.2)) * s
    hb = u(rng, 0.36, 0.42) * s
    tank_d, tank_w = u(rng, 0.16, 0.22) * s, u(rng, 0.38, 0.48) * s
    tank_h = (u(rng, 0.06, 0.1) if family == "tankless" else u(rng, 0.3, 0.4)) * s
    a = Assembly("Toilet")
    x_tank = 0.0
    bowl_x = x_tank - tank_d / 2 - r - 0.02 * s
    shapes = [
        box((tank_d, tank_w, tank_h), (x_tank, 0, hb + tank_h / 2 + 0.05 * s), name="tank", rgba=rgba),
        box((tank_d, r * 1.1, hb + 0.05 * s), (x_tank, 0, (hb + 0.05 * s) / 2), name="body", rgba=rgba),
        cylinder(r, hb * 0.55, (bowl_x, 0, hb - hb * 0.55 / 2), name="bowl", rgba=rgba),
        box((2 * r * 0.7, r * 0.9, hb * 0.5), (bowl_x + 0.03 * s, 0, hb * 0.25), name="pedestal", rgba=rgba),
        cylinder(r * 0.75, 0.004, (bowl_x, 0, hb + 0.002), name="water", rgba=(0.6, 0.75, 0.85, 1.0), collision=False),
    ]
    if family != "tankless" and rng.random() < 0.6:
        shapes.append(box((0.05 * s, 0.08 * s, 0.02 * s), (x_tank - tank_d / 2 - 0.025 * s, tank_w * 0.3, hb + 0.05 * s + tank_h * 0.85), name="flush_lever", rgba=color(rng, "metal")))
    body = a.body(shapes)
    ts, tl = u(rng, 0.025, 0.04) * s, u(rng, 0.02, 0.035) * s
    xh = x_tank - tank_d / 2 - tl - ts - 2 * GAP
    L = xh - (bowl_x - r)
    seat = a.part(
        body, [cylinder(L / 2, ts, (-L / 2, 0, ts / 2), name="seat", rgba=seat_rgba)], semantic="seat",
        joint_type="revolute", xyz=(xh, 0, hb + GAP), axis=(0.0, 1.0, 0.0), upper=u(rng, 1.4, 1.52),
    )
    # the lid rests on the seat and hinges on it: lifting the seat carries the lid (as on a real
    # toilet, and without two sibling hinges jamming each other)
    lid = [cylinder(L / 2 + 0.005, tl, (-L / 2 - 0.005, 0, tl / 2), name="lid", rgba=seat_rgba)]
    a.part(
        seat, lid, semantic="lid", joint_type="revolute", xyz=(0.002, 0, ts + GAP),
        axis=(0.0, 1.0, 0.0), upper=u(rng, 1.4, 1.52),
    )
    return a.build({"family": family, "size": s, "bowl_radius": r, "bowl_height": hb, "tank": [tank_d, tank_w, tank_h]})


@register_generator("FoldingChair", ("standard", "high_back", "wide_seat"))
def folding_chair(rng: np.random.Generator, family: str) -> ObjectModel:
    """Proportion families: a standard chair, one with a high back, one with a wide, shallow seat
    (their bands of back height and seat width do not overlap)."""
    s = u(rng, 1.25, 1.5)
    frame_rgba = color(rng, choice(rng, ["metal", "dark", "wood"]))
    seat_rgba = color(rng, choice(rng, ["wood", "bright", "dark", "plastic"]))
    w = (u(rng, 0.52, 0.58) if family == "wide_seat" else u(rng, 0.4, 0.46)) * s
    d = (u(rng, 0.34, 0.38) if family == "wide_seat" else u(rng, 0.39, 0.45)) * s
    hs = u(rng, 0.42, 0.48) * s
    hb = (u(rng, 0.98, 1.08) if family == "high_back" else u(rng, 0.75, 0.88)) * s
    lw = 0.025 * s
    a = Assembly("FoldingChair")
    shapes = []
    for sy in (-1, 1):
        y = sy * (w / 2 + lw / 2 + GAP)
        shapes.append(box((lw, lw, hb), (d / 2, y, hb / 2), name="back_leg", rgba=frame_rgba))  # rear posts
        shapes.append(box((lw, lw, hs), (-d / 2 + lw, y, hs / 2), name="front_leg", rgba=frame_rgba))
        shapes.append(box((d, lw, lw), (0, y, hs * 0.35), name="rail", rgba=frame_rgba))
    shapes.append(box((lw, w + 2 * lw, hb - hs - 0.12 * s), (d / 2 + lw, 0, hs + 0.12 * s + (hb - hs - 0.12 * s) / 2), name="backrest", rgba=seat_rgba))
    shapes.append(box((lw, w + 2 * lw + 2 * GAP, lw), (-d / 2 + lw, 0, hs * 0.2), name="rail", rgba=frame_rgba))
    body = a.body(shapes, semantic="frame")
    st = u(rng, 0.025, 0.04) * s
    xh = d / 2 - lw / 2 - GAP
    L = d - lw
    a.part(
        body, [box((L, w, st), (-L / 2, 0, st / 2), name="seat", rgba=seat_rgba)], semantic="seat",
        joint_type="revolute", xyz=(xh, 0, hs), axis=(0.0, 1.0, 0.0), upper=u(rng, 1.3, 1.5),
    )
    return a.build({"family": family, "size": s, "seat_width": w, "seat_depth": d, "seat_height": hs, "back_height": hb})
