"""Natural-language task instructions for a part of an object, e.g. "pull open the top drawer of
the cabinet"."""

from __future__ import annotations

import numpy as np

from robmrag.assets.categories import get_category

# {p} = "top " (position and a space, or ""), {n} = a name of the object
TEMPLATES: dict[str, list[str]] = {
    "drawer": ["pull open the {p}drawer of the {n}", "open the {p}drawer of the {n}", "slide out the {p}drawer of the {n}",
               "pull the {p}drawer out of the {n}"],
    "door": ["open the {p}door of the {n}", "swing open the {p}door of the {n}", "pull the {p}door of the {n} open",
             "open the {n}'s {p}door"],
    "lid": ["lift the {p}lid of the {n}", "open the {p}lid of the {n}", "flip up the {p}lid of the {n}", "raise the {n}'s {p}lid"],
    "seat": ["lift the {p}seat of the {n}", "fold up the seat of the {n}", "raise the {n}'s seat"],
    "button": ["press the {p}button on the {n}", "push the {p}button of the {n}", "press the {n}'s {p}button"],
    "cap": ["pull the cap off the {n}", "remove the cap of the {n}", "take the cap off the {n}", "open the cap of the {n}"],
    "screen": ["tilt the screen of the {n}", "tilt the {n}'s screen back", "adjust the tilt of the {n}'s screen"],
    "leg": ["open the {n}", "spread the handles of the {n}", "open the jaws of the {n}"],
    "blade": ["open the blades of the {n}", "spread the {n} open", "open the {n}"],
    "arm": ["raise the arm of the {n}", "tilt the arm of the {n}", "move the {n}'s arm"],
    "head": ["tilt the head of the {n}", "adjust the shade of the {n}", "tilt up the {n}'s head"],
    "pump": ["pull up the pump of the {n}", "operate the pump on the {n}", "move the pump head of the {n}"],
    "slider": ["move the lever of the {n}", "slide the {n}'s lever", "push the slider of the {n}"],
    "knob": ["turn the {p}knob of the {n}", "rotate the {p}knob on the {n}", "twist the {n}'s {p}knob"],
    "wheel": ["scroll the wheel of the {n}", "turn the scroll wheel of the {n}", "roll the {n}'s wheel"],
    "handle": ["pull up the handle of the {n}", "extend the handle of the {n}", "pull out the {n}'s handle"],
    "tray": ["pull out the tray of the {n}", "open the paper tray of the {n}", "slide out the {n}'s tray"],
    "lever": ["lift the {p}lever of the {n}", "turn the {p}lever on the {n}", "move the {n}'s {p}lever"],
    "spout": ["swivel the spout of the {n}", "turn the {n}'s spout", "rotate the spout of the {n}"],
}
GENERIC = ["move the {p}{s} of the {n}", "operate the {p}{s} of the {n}", "open the {n}'s {p}{s}"]


def make_instruction(category: str, semantic: str, rng: np.random.Generator, position: str | None = None) -> str:
    """A varied instruction for moving the ``semantic`` part of a ``category`` object.

    ``position`` (``top``, ``left``, ...) is woven in where the phrasing allows. The object is
    named with one of the category's ``names``; the result is never just the category name.
    """
    cat = get_category(category)
    name = cat.names[int(rng.integers(len(cat.names)))]
    templates = TEMPLATES.get(semantic, GENERIC)
    t = templates[int(rng.integers(len(templates)))]
    p = f"{position.strip()} " if position and position.strip() and position != "only" else ""
    text = t.format(p=p, n=name, s=semantic.replace("_", " "))
    return " ".join(text.split())
