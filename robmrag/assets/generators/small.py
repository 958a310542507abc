"""Small household objects: lighters, scissors, pliers, bottles, pots, kettles, dispensers, faucets
and suitcases."""

from __future__ import annotations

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
    shifted,
    u,
)
from robmrag.assets.urdf import Shape, box, cylinder


@register_generator("Lighter", ("side", "back", "squat_side"))
def lighter(rng: np.random.Generator, family: str) -> ObjectModel:
    """A flip-top (Zippo-style) lighter: the lid hinges on one narrow side of the case and swings
    over in the plane of the wide faces. ``side``: the wide face looks at the camera, the hinge is
    on the +y narrow side (axis along x); ``back``: the lighter is turned a quarter turn, its
    narrow face toward the camera and the hinge on the back narrow side (axis along y);
    ``squat_side``: a short, wide case hinged on the side."""
    W, D = (u(rng, 0.6, 0.75), u(rng, 0.25, 0.35)) if family == "squat_side" else (u(rng, 0.45, 0.58), u(rng, 0.22, 0.3))
    Hb = u(rng, 0.38, 0.5) if family == "squat_side" else u(rng, 0.62, 0.85)
    Hl = u(rng, 0.22, 0.32)
    rgba = color(rng, choice(rng, ["metal", "bright", "dark"]))
    lid_rgba = rgba if rng.random() < 0.7 else contrast(rgba, 0.2)
    hinge = "back" if family == "back" else "side"
    a = Assembly("Lighter")
    # (x, y) extents of the case: the wide dimension W runs across the hinge's swing
    ex, ey = (W, D) if hinge == "back" else (D, W)
    wide = (1.0, 0.0) if hinge == "back" else (0.0, 1.0)
    body = a.body([
        box((ex, ey, Hb), (0, 0, Hb / 2), name="body", rgba=rgba),
        box((ex * 0.6 if hinge == "side" else ex * 0.25, ey * 0.25 if hinge == "side" else ey * 0.6, Hl * 0.6),
            (-W * 0.15 * wide[0], W * 0.15 * wide[1], Hb + Hl * 0.3), name="chimney", rgba=(0.75, 0.75, 0.77, 1.0)),
        cylinder(0.05, 0.06, (W * 0.15 * wide[0], -W * 0.15 * wide[1], Hb + 0.06), axis="y" if hinge == "side" else "x",
                 name="flint_wheel", rgba=(0.4, 0.4, 0.42, 1.0)),
    ])
    upper = u(rng, 1.6, 2.6)
    if hinge == "back":
        lid_on_top(a, body, x0=-W / 2, x1=W / 2, W=D, z=Hb, t=Hl, rgba=lid_rgba, upper=upper)
    else:
        # side hinge on the +y top edge: the lid swings up and over to the +y side (axis -x)
        a.part(body, [box((D, W, Hl), (0, -W / 2, Hl / 2), name="lid", rgba=lid_rgba)], semantic="lid", joint_type="revolute",
               xyz=(0.0, W / 2, Hb + GAP), axis=(-1.0, 0.0, 0.0), upper=upper)
    return a.build({"family": family, "width": W, "depth": D, "body_height": Hb, "lid_height": Hl, "hinge": hinge})


def _two_leg_tool(rng: np.random.Generator, category: str, semantic: str, *, jaw: float, grip: float,
                  upper: tuple[float, float], family: str, heavy: bool = False) -> ObjectModel:
    """Scissors and pliers: two legs crossing at a vertical pivot, lying flat; one leg is the body.

    Each leg is one rigid piece: its jaw/blade points to +y, its handle to -y and splays to the
    leg's side in x (``sgn``); opening turns a leg so that its handle *and* its jaw move further
    out to their own sides, as the crossing legs of real pliers and scissors do. The moving leg
    is the one whose longer arm (the handle of pliers, the blade of scissors) swings out toward
    the front (-x, the camera side), so that its outer side face is a surface a pull can open.
    Handles lie side by side on the table (grips about as thick as wide, as on real tools).
    """
    rgba = color(rng, "metal")
    grip_rgba = color(rng, choice(rng, ["bright", "dark", "plastic"]))
    t = u(rng, 0.075, 0.09) if heavy else u(rng, 0.05, 0.065)
    wj = u(rng, 0.15, 0.18) if heavy else u(rng, 0.1, 0.13)
    ring = bool(rng.random() < 0.5) if category == "Scissors" else False
    hh = round(max(t * 1.3, wj * u(rng, 0.8, 1.0)), 4)  # grip height (pliers)
    rr = u(rng, 0.11, 0.16)
    a = Assembly(category)

    def leg(sgn: float, z: float, z_floor: float) -> list:
        # jaw/blade toward +y, handle toward -y, handle splayed by sgn in x; ``z_floor`` is the
        # table height (z = 0 of the object) in the leg's frame
        off = sgn * wj * 0.6
        wb = wj * 0.75 if semantic == "blade" else wj  # scissor blades are narrower than plier jaws
        shapes = [
            box((wb, jaw, t), (0, jaw / 2, z), name="blade" if semantic == "blade" else "jaw", rgba=rgba),
            box((wj * 0.8, grip * 0.25, t), (off * 0.5, -grip * 0.125, z), name="shank", rgba=rgba),
        ]
        if ring or category == "Scissors":
            shapes.append(cylinder(rr, t, (off + sgn * rr * 0.5, -grip * 0.25 - rr, z), name="handle", rgba=grip_rgba))
        else:
            shapes.append(box((wj * 1.1, grip * 0.75, hh), (off, -grip * 0.25 - grip * 0.375, z_floor + GAP + hh / 2), name="handle", rgba=grip_rgba))
        return shapes

    # the moving leg's longer arm opens toward -x: pliers move the leg whose handle is in front,
    # scissors the leg whose blade opens to the front (its handle is the back one)
    s_mov = -1.0 if category == "Pliers" else 1.0
    z_j = t + GAP + t / 2 + (0.003 if not ring else 0)
    body = a.body(leg(-s_mov, t / 2, 0.0) + [cylinder(wj * 0.35, t * 2 + GAP + 0.01, (0, 0, t + GAP / 2), name="pivot", rgba=contrast(rgba, 0.2))], semantic=semantic)
    # +q about +z swings +y (the jaw) toward -x: the open direction of the leg with sgn = +1
    a.part(body, leg(s_mov, 0.0, -z_j), semantic=semantic, joint_type="revolute", xyz=(0.0, 0.0, z_j),
           axis=(0.0, 0.0, s_mov), upper=u(rng, *upper))
    return a.build({"family": family, "jaw_length": jaw, "grip_length": grip, "thickness": t, "width": wj})


@register_generator("Scissors", ("long_blade", "short_blade", "heavy"))
def scissors(rng: np.random.Generator, family: str) -> ObjectModel:
    """Proportion families: long blades, short blades with long grips, or heavy shears (thick,
    wide legs); their bands of blade length and leg width do not overlap."""
    jaw, grip = {"long_blade": (u(rng, 0.88, 1.0), u(rng, 0.33, 0.4)),
                 "short_blade": (u(rng, 0.58, 0.7), u(rng, 0.44, 0.52)),
                 "heavy": (u(rng, 0.74, 0.84), u(rng, 0.38, 0.46))}[family]
    return _two_leg_tool(rng, "Scissors", "blade", jaw=jaw, grip=grip, upper=(0.5, 0.9), family=family,
                         heavy=family == "heavy")


@register_generator("Pliers", ("long_nose", "combination", "heavy"))
def pliers(rng: np.random.Generator, family: str) -> ObjectModel:
    """Proportion families: long-nose pliers, combination pliers (short jaws, long grips) or heavy
    pliers (thick, wide legs); their bands of jaw length and leg width do not overlap."""
    jaw, grip = {"long_nose": (u(rng, 0.46, 0.56), u(rng, 0.72, 0.82)),
                 "combination": (u(rng, 0.28, 0.36), u(rng, 0.9, 1.1)),
                 "heavy": (u(rng, 0.36, 0.44), u(rng, 0.8, 0.9))}[family]
    return _two_leg_tool(rng, "Pliers", "leg", jaw=jaw, grip=grip, upper=(0.3, 0.55), family=family,
                         heavy=family == "heavy")


@register_generator("Bottle", ("round", "square", "flask"))
def bottle(rng: np.random.Generator, family: str) -> ObjectModel:
    """A round bottle, a square one, or a tall narrow flask."""
    r, H = (u(rng, 0.13, 0.17), u(rng, 1.2, 1.4)) if family == "flask" else (u(rng, 0.19, 0.3), u(rng, 0.8, 1.1))
    square = family == "square"
    rgba = color(rng, choice(rng, ["bright", "plastic", "appliance"]))
    cap_rgba = color(rng, choice(rng, ["bright", "dark", "plastic", "metal"]))
    rn, hn = u(rng, 0.06, 0.1), u(rng, 0.08, 0.16)
    hs = u(rng, 0.08, 0.15)
    a = Assembly("Bottle")
    shapes = [box((2 * r, 2 * r, H), (0, 0, H / 2), name="body", rgba=rgba)] if square else [cylinder(r, H, (0, 0, H / 2), name="body", rgba=rgba)]
    shapes.append(cylinder((r + rn) / 2, hs, (0, 0, H + hs / 2), name="shoulder", rgba=rgba))
    shapes.append(cylinder(rn, hn, (0, 0, H + hs + hn / 2), name="neck", rgba=rgba))
    if rng.random() < 0.6:
        shapes.append(cylinder(r + 0.003, H * 0.35, (0, 0, H * 0.45), name="label", rgba=color(rng, "plastic")) if not square else box((2 * r + 0.006, 2 * r + 0.006, H * 0.35), (0, 0, H * 0.45), name="label", rgba=color(rng, "plastic")))
    body = a.body(shapes)
    hc = u(rng, 0.08, 0.14)
    rc = rn + u(rng, 0.012, 0.03)
    z_top = H + hs + hn
    # the cap screws over the neck: its lower 60% overlaps it (parent and child do not collide)
    a.part(body, [cylinder(rc, hc, (0, 0, hc / 2), name="cap", rgba=cap_rgba)], semantic="cap", joint_type="prismatic",
           xyz=(0.0, 0.0, z_top - 0.6 * hc + GAP), axis=(0.0, 0.0, 1.0), upper=round(0.6 * hc + u(rng, 0.1, 0.2), 4))
    return a.build({"family": family, "radius": r, "height": H, "neck_radius": rn, "cap_height": hc,
                    "body": "square" if square else "round"})


@register_generator("KitchenPot", ("two_handles", "long_handle", "stock_pot"))
def kitchen_pot(rng: np.random.Generator, family: str) -> ObjectModel:
    """A casserole with two side handles, a saucepan with one long handle, or a tall stock pot
    with two side handles."""
    r, H = (u(rng, 0.3, 0.38), u(rng, 0.55, 0.7)) if family == "stock_pot" else (u(rng, 0.38, 0.5), u(rng, 0.28, 0.45))
    rgba = color(rng, choice(rng, ["metal", "dark", "bright"]))
    lid_rgba = rgba if rng.random() < 0.5 else color(rng, choice(rng, ["metal", "dark"]))
    kind = "long_handle" if family == "long_handle" else "two_handles"
    a = Assembly("KitchenPot")
    shapes = [cylinder(r, H, (0, 0, H / 2), name="body", rgba=rgba)]
    hr = color(rng, choice(rng, ["dark", "metal"]))
    if kind == "two_handles":
        for sy in (-1, 1):
            shapes.append(box((0.16, 0.12, 0.04), (0, sy * (r + 0.05), H * 0.85), name="pot_handle", rgba=hr))
    else:
        sy = choice(rng, [-1, 1])
        hl = u(rng, 0.45, 0.7)
        shapes.append(box((0.08, hl, 0.04), (0, sy * (r + hl / 2 - 0.02), H * 0.85), name="pot_handle", rgba=hr))
    body = a.body(shapes)
    tl = u(rng, 0.02, 0.035)
    lid = [cylinder(r + 0.01, tl, (0, 0, tl / 2), name="lid", rgba=lid_rgba)]
    if rng.random() < 0.6:
        lid += [cylinder(0.02, 0.05, (0, 0, tl + 0.025), name="handle", rgba=hr), cylinder(0.06, 0.035, (0, 0, tl + 0.06), name="handle", rgba=hr)]
    else:
        lid += [box((0.03, 0.04, 0.05), (0, sy, tl + 0.025), name="handle", rgba=hr) for sy in (-0.08, 0.08)]
        lid.append(box((0.05, 0.22, 0.03), (0, 0, tl + 0.065), name="handle", rgba=hr))
    a.part(body, lid, semantic="lid", joint_type="prismatic", xyz=(0.0, 0.0, H + GAP), axis=(0.0, 0.0, 1.0), upper=u(rng, 0.2, 0.35))
    return a.build({"family": family, "radius": r, "height": H, "handles": kind})


@register_generator("Kettle", ("electric", "stovetop", "tall_electric"))
def kettle(rng: np.random.Generator, family: str) -> ObjectModel:
    """An electric jug kettle on a base plate, a stovetop kettle with a spout, or a tall, narrow
    electric one."""
    r, H = (u(rng, 0.2, 0.24), u(rng, 0.85, 1.0)) if family == "tall_electric" else (u(rng, 0.26, 0.35), u(rng, 0.6, 0.8))
    rgba = color(rng, choice(rng, ["metal", "appliance", "bright", "dark"]))
    electric = family != "stovetop"
    a = Assembly("Kettle")
    z0 = 0.06 if electric else 0.0
    shapes = [cylinder(r, H, (0, 0, z0 + H / 2), name="body", rgba=rgba)]
    if electric:
        shapes.append(cylinder(r + 0.03, z0, (0, 0, z0 / 2), name="base_plate", rgba=color(rng, "dark")))
    hcol = contrast(rgba, 0.25)
    # handle at the back (+x)
    shapes.append(box((0.06, 0.07, H * 0.7), (r + 0.14, 0, z0 + H * 0.5), name="kettle_handle", rgba=hcol))
    for zf in (0.2, 0.8):
        shapes.append(box((0.16, 0.06, 0.06), (r + 0.06, 0, z0 + H * zf), name="kettle_handle", rgba=hcol))
    if family == "stovetop":  # spout toward the front-left
        shapes.append(Shape("cylinder", (0.05, 0.35, 0.0), (-r - 0.06, 0.0, z0 + H * 0.6), (0.0, -0.7, 0.0), "spout", rgba))
    body = a.body(shapes)
    lr = r * u(rng, 0.6, 0.85)
    lid_rgba = rgba if rng.random() < 0.6 else hcol
    lid_on_top(a, body, x0=-lr, x1=lr, W=2 * lr, z=z0 + H, t=u(rng, 0.03, 0.05), rgba=lid_rgba, upper=u(rng, 1.2, 1.7),
               shape="cylinder", handle=choice(rng, ["tab", "tab", "none"]), handle_rgba=hcol)
    return a.build({"family": family, "radius": r, "height": H, "lid_radius": lr,
                    "base_plate": electric})


@register_generator("Dispenser", ("round_pump", "square_pump", "flip_lid"))
def dispenser(rng: np.random.Generator, family: str) -> ObjectModel:
    """A round or a square pump bottle, or a bottle with a flip-top lid."""
    r, H = u(rng, 0.2, 0.3), u(rng, 0.7, 1.0)
    square = family == "square_pump"
    rgba = color(rng, choice(rng, ["bright", "plastic", "appliance"]))
    pump_rgba = color(rng, choice(rng, ["dark", "plastic", "metal"]))
    kind = "flip_lid" if family == "flip_lid" else "pump"
    a = Assembly("Dispenser")
    shapes = [box((2 * r, 2 * r, H), (0, 0, H / 2), name="body", rgba=rgba)] if square else [cylinder(r, H, (0, 0, H / 2), name="body", rgba=rgba)]
    rn = u(rng, 0.06, 0.09)
    hn = u(rng, 0.05, 0.09)
    shapes.append(cylinder(rn, hn, (0, 0, H + hn / 2), name="collar", rgba=pump_rgba))
    body = a.body(shapes)
    if kind == "pump":
        stem_h, hh = u(rng, 0.1, 0.18), u(rng, 0.06, 0.09)
        nl = u(rng, 0.18, 0.3)
        pump = [
            cylinder(0.025, stem_h, (0, 0, stem_h / 2), name="pump_stem", rgba=pump_rgba),
            box((0.16, 0.14, hh), (-0.02, 0, stem_h + hh / 2), name="pump", rgba=pump_rgba),
            box((nl, 0.05, 0.04), (-0.02 - nl / 2, 0, stem_h + hh * 0.6), name="nozzle", rgba=pump_rgba),
        ]
        # the pump head rests pressed (lower limit) and pulls up; see robmrag.assets.generators.base
        a.part(body, pump, semantic="pump", joint_type="prismatic", xyz=(0.0, 0.0, H + hn + GAP), axis=(0.0, 0.0, 1.0), upper=u(rng, 0.05, 0.1))
    else:
        lid_on_top(a, body, x0=-rn - 0.03, x1=rn + 0.03, W=2 * rn + 0.06, z=H + hn, t=u(rng, 0.04, 0.06), rgba=pump_rgba,
                   upper=u(rng, 1.6, 2.2), shape="cylinder", handle="tab")
    return a.build({"family": family, "radius": r, "height": H,
                    "body": "square" if square else "round"})


@register_generator("Faucet", ("single_lever", "single_lever_swivel", "two_handles"))
def faucet(rng: np.random.Generator, family: str) -> ObjectModel:
    """A single-lever mixer with a fixed or a swivelling spout, or a two-handle faucet (its spout
    swivels or not)."""
    rgba = color(rng, "metal", 0.02)
    kind = "two_handles" if family == "two_handles" else "single_lever"
    cr, ch = u(rng, 0.06, 0.1), u(rng, 0.55, 0.85)
    sl, zs = u(rng, 0.45, 0.7), ch * u(rng, 0.55, 0.75)
    swivel = {"single_lever": False, "single_lever_swivel": True}.get(family, bool(rng.random() < 0.5))
    a = Assembly("Faucet")
    shapes = [
        box((0.35, 0.3 if kind == "single_lever" else 0.9, 0.04), (0.05, 0, 0.02), name="deck_plate", rgba=contrast(rgba, 0.1)),
        cylinder(cr, ch, (0, 0, 0.04 + ch / 2), name="body", rgba=rgba),
    ]
    spout = [
        cylinder(cr + 0.012, 0.1, (0, 0, 0), name="spout", rgba=rgba),
        box((sl, 0.07, 0.07), (-sl / 2, 0, 0), name="spout", rgba=rgba),
        cylinder(0.04, 0.12, (-sl + 0.035, 0, -0.06), name="nozzle", rgba=rgba),
    ]
    if swivel:
        body = a.body(shapes)
        a.part(body, spout, semantic="spout", joint_type="revolute", xyz=(0.0, 0.0, 0.04 + zs), axis=(0.0, 0.0, 1.0), upper=u(rng, 0.8, 1.3))
    else:
        body = a.body(shapes + shifted(spout, dz=0.04 + zs))
    lever_rgba = rgba if rng.random() < 0.7 else color(rng, choice(rng, ["dark", "bright"]))
    if kind == "single_lever":
        ll = u(rng, 0.25, 0.38)
        lever = [
            cylinder(cr * 0.9, 0.06, (0, 0, 0.03), name="lever_base", rgba=lever_rgba),
            box((ll, 0.05, 0.035), (-ll / 2, 0, 0.075), name="lever", rgba=lever_rgba),
        ]
        # the lever points forward; lifting its front end is +q about +y, gravity rests it on q=0
        a.part(body, lever, semantic="lever", joint_type="revolute", xyz=(0.0, 0.0, 0.04 + ch + GAP), axis=(0.0, 1.0, 0.0), upper=u(rng, 0.5, 0.9))
    else:
        hy = u(rng, 0.28, 0.38)
        labels = horizontal_labels(2)
        for lab, sy in zip(labels, (1.0, -1.0), strict=True):
            hl = u(rng, 0.12, 0.18)
            handle = [
                cylinder(0.04, 0.12, (0, 0, 0.06), name="lever_base", rgba=lever_rgba),
                box((hl, 0.04, 0.035), (-hl / 2 + 0.02, 0, 0.12), name="lever", rgba=lever_rgba),
            ]
            # the handles turn about their vertical stems (no gravity load)
            a.part(body, handle, semantic="lever", joint_type="revolute", xyz=(0.05, sy * hy, 0.04 + GAP), axis=(0.0, 0.0, sy), upper=u(rng, 1.2, 1.6), position=lab)
    return a.build({"family": family, "column_radius": cr, "column_height": ch, "spout_length": sl, "swivel": swivel})


@register_generator("Suitcase", ("upright", "flat", "briefcase"))
def suitcase(rng: np.random.Generator, family: str) -> ObjectModel:
    """An upright trolley case with a telescoping handle, a suitcase lying flat (its lid opens),
    or a thin briefcase lying flat."""
    rgba = color(rng, choice(rng, ["dark", "bright", "metal", "plastic"]))
    kind = "upright" if family == "upright" else "flat"
    a = Assembly("Suitcase")
    if kind == "upright":
        W, D, H = u(rng, 0.6, 0.85), u(rng, 0.3, 0.45), u(rng, 0.9, 1.25)
        wr = 0.05
        shapes = [box((D, W, H), (0, 0, 2 * wr + H / 2), name="body", rgba=rgba)]
        for sx in (-1, 1):
            for sy in (-1, 1):
                shapes.append(cylinder(wr, 0.04, (sx * (D / 2 - wr), sy * (W / 2 - wr - 0.02), wr), axis="y", name="wheel", rgba=(0.1, 0.1, 0.1, 1.0)))
        shapes += front_handle("bar", (0, 0, 2 * wr + H), along="y", length=0.25, rgba=contrast(rgba, 0.3), face="+z", size=0.03)
        shapes.append(box((0.006, W * 0.9, 0.015), (-D / 2 - 0.003, 0, 2 * wr + H * 0.5), name="zipper", rgba=contrast(rgba, 0.2), collision=False))
        body = a.body(shapes)
        rl = H * u(rng, 0.6, 0.8)
        sep = W * u(rng, 0.5, 0.7)
        grip_rgba = contrast(rgba, 0.35)
        th = [box((0.04, 0.04, rl), (0, sy * sep / 2, -rl / 2 + 0.04), name="handle_rod", rgba=(0.6, 0.6, 0.62, 1.0)) for sy in (-1, 1)]
        th.append(box((0.06, sep + 0.06, 0.05), (0, 0, 0.065), name="handle", rgba=grip_rgba))
        # the telescoping handle rests retracted (lower limit) and pulls up
        a.part(body, th, semantic="handle", joint_type="prismatic", xyz=(D / 2 - 0.06, 0.0, 2 * wr + H + GAP), axis=(0.0, 0.0, 1.0), upper=round(rl * u(rng, 0.6, 0.85), 4))
        params = {"family": family, "width": W, "depth": D, "height": H}
    else:
        if family == "briefcase":
            W, D, Hb, Hl = u(rng, 0.85, 1.0), u(rng, 0.5, 0.6), u(rng, 0.07, 0.1), u(rng, 0.05, 0.07)
        else:
            W, D, Hb, Hl = u(rng, 0.9, 1.2), u(rng, 0.62, 0.8), u(rng, 0.15, 0.22), u(rng, 0.1, 0.16)
        body = a.body([box((D, W, Hb), (0, 0, Hb / 2), name="body", rgba=rgba)])
        lid = [box((D, W, Hl), (-D / 2, 0, Hl / 2), name="lid", rgba=rgba)]
        lid += front_handle("bar", (-D, 0, Hl / 2), along="y", length=0.3, rgba=contrast(rgba, 0.3), size=0.03)
        a.part(body, lid, semantic="lid", joint_type="revolute", xyz=(D / 2, 0.0, Hb + GAP), axis=(0.0, 1.0, 0.0), upper=u(rng, 1.6, 2.0))
        params = {"family": family, "width": W, "depth": D, "base_height": Hb, "lid_height": Hl}
    return a.build(params)
