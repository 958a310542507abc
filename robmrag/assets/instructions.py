"""Natural-language task instructions for a part of an object, e.g. "pull open the top drawer of
the cabinet".

The part is named by its semantic label: the project's own words (``door``, ``drawer``, ``lid``,
...) or PartNet-Mobility's labels as its ``semantics.txt`` writes them (``rotation_door``,
``cabinet_door``, ``shaft``, ...), which :data:`PARTNET_LABELS` maps onto the words the templates
know; with the joint type (``prismatic``) a door or lid that slides gets sliding phrasings. An
unknown label gets one warning and a generic sentence that still names it.
"""

from __future__ import annotations

import warnings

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
#: Phrasings of parts that slide (a prismatic joint) where the word's own suggest a hinge.
SLIDING = {
    "door": ["slide open the {p}door of the {n}", "push the {p}door of the {n} aside",
             "slide the {n}'s {p}door open"],
    "lid": ["slide open the {p}lid of the {n}", "slide the {n}'s {p}lid off",
            "push the {p}lid of the {n} aside"],
}
#: PartNet-Mobility ``semantics.txt`` labels -> the part word of :data:`TEMPLATES` (labels that
#: public code reads from the dataset's files; the project's own words map to themselves).
PARTNET_LABELS: dict[str, str] = {
    "rotation_door": "door", "cabinet_door": "door", "other_leaf": "door", "surface_board": "door",
    "glass_door": "door", "slider_door": "door", "translation_door": "door",
    "slider_drawer": "drawer", "rotation_lid": "lid", "slider_lid": "lid", "cover_lid": "lid",
    "pressing_lid": "lid", "shaft": "screen", "display": "screen", "switch": "lever",
    "toggle_button": "button", "pressing_button": "button", "rotation_button": "knob",
    "caster": "wheel", "pump_lid": "pump", "nozzle": "spout", "portafilter": "handle",
}
_WARNED: set[str] = set()


def part_joint_type(asset: object, part: object) -> str | None:
    """The joint type :func:`make_instruction` is given: a PartNet-Mobility part's (its labels
    say little about how the part moves); ``None`` for procedural parts, whose words already
    do."""
    return getattr(part, "joint_type", None) if getattr(asset, "source", "") == \
        "partnet-mobility" else None


def part_word(semantic: str) -> str | None:
    """The template word of a semantic label (``None``: unknown, a generic sentence)."""
    s = semantic.strip().lower()
    if s in TEMPLATES:
        return s
    return PARTNET_LABELS.get(s)


def make_instruction(category: str, semantic: str, rng: np.random.Generator,
                     position: str | None = None, joint_type: str | None = None) -> str:
    """A varied instruction for moving the ``semantic`` part of a ``category`` object.

    ``position`` (``top``, ``left``, ...) is woven in where the phrasing allows. The object is
    named with one of the category's ``names``; the result is never just the category name.
    ``joint_type`` (``prismatic`` / ``revolute``, given for PartNet-Mobility parts) picks sliding
    phrasings for a door or lid that slides. A label neither the project nor
    :data:`PARTNET_LABELS` knows warns once and gets a generic sentence naming it.
    """
    cat = get_category(category)
    name = cat.names[int(rng.integers(len(cat.names)))]
    word = part_word(semantic)
    if word is None and semantic not in _WARNED:
        _WARNED.add(semantic)
        warnings.warn(f"instructions: unknown part label {semantic!r} ({category}): a generic "
                      "sentence; known: the project's words and PartNet-Mobility's labels of "
                      "robmrag.assets.instructions.PARTNET_LABELS", stacklevel=2)
    if word is not None and joint_type == "prismatic" and word in SLIDING:
        templates = SLIDING[word]
    else:
        templates = TEMPLATES.get(word or "", GENERIC)
    t = templates[int(rng.integers(len(templates)))]
    p = f"{position.strip()} " if position and position.strip() and position != "only" else ""
    text = t.format(p=p, n=name, s=semantic.replace("_", " "))
    return " ".join(text.split())
