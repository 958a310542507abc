"""What the MLLM is given: :class:`GenerationInput` and the prompt built from it.

The prompt is this project's own wording (not the released sentences, PROTOCOL 4.2). It says:
the robot (an arm with a flying suction gripper), the task, what each image is (observation,
reference contact frame with its pose drawn, optionally the reference's completion frame), the
reference values, the conventions (point = normalised (row, col) of the observation; directions
= unit vectors in the camera frame, x forward, y left, z up; up points into the surface) and the
exact output line, which is the canonical format of :func:`robmrag.generate.answer.format_answer`.

Without retrieval (the no-retrieval ablation) the reference sentences are replaced by one that
says no reference is available; with a 2D-only reference (no 3D directions) only its point is
given.

Images are returned in the order the text names them: observation, reference, completion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: The output line the prompt asks for (the canonical answer format, placeholders in it).
OUTPUT_TEMPLATE = (
    "Contact point is (row, col), gripper up direction is [x, y, z], "
    "gripper forward direction is [x, y, z]."
)


def _f2(v: float) -> str:
    """Two decimals, never ``-0.00`` (as :func:`~robmrag.generate.answer.format_answer`)."""
    return f"{round(float(v), 2) + 0.0:.2f}"


def _check_rgb(name: str, a: object) -> np.ndarray:
    if not isinstance(a, np.ndarray) or a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        desc = (f"{a.dtype} array of shape {a.shape}" if isinstance(a, np.ndarray)
                else type(a).__name__)
        raise ValueError(f"{name} must be an (H, W, 3) uint8 RGB array, got {desc}")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name} is empty: shape {a.shape}")
    return a


def _vec3(name: str, v: Sequence[float] | None) -> tuple[float, float, float] | None:
    if v is None:
        return None
    t = tuple(float(x) for x in v)
    if len(t) != 3 or not all(math.isfinite(x) for x in t):
        raise ValueError(f"{name} must be 3 finite numbers, got {v!r}")
    n = math.sqrt(sum(x * x for x in t))
    if n < 1e-9:
        raise ValueError(f"{name} is the zero vector")
    return (t[0] / n, t[1] / n, t[2] / n)


@dataclass(frozen=True)
class GenerationInput:
    """Everything the MLLM is shown for one episode.

    Attributes:
        observation: (H, W, 3) uint8 RGB of the current view (the image the answer's point
            refers to).
        instruction: The task text, e.g. ``"pull open the top drawer of the cabinet"``.
        reference_image: (h, w, 3) uint8 RGB of the retrieved (and refined) reference contact
            frame with its pose drawn (red contact dot, up/forward arrows), or ``None`` for the
            no-retrieval ablation.
        completion_image: The reference's completion frame (after the pull), or ``None``.
            Only allowed with a reference image.
        reference_contact: The reference contact point, normalised ``(row / h, col / w)`` in
            [0, 1], or ``None`` (unknown, or no reference).
        reference_up: The reference gripper up direction (camera frame: x forward, y left,
            z up; made unit), or ``None`` (a 2D-only reference).
        reference_forward: The reference gripper forward direction, or ``None``.
        object_name: The object's noun (the released prompt names the ground-truth category),
            or ``None`` to leave it to the instruction.
        image_size: ``(H, W)`` the answer's point is normalised by; ``None`` means the
            observation's own size.
    """

    observation: np.ndarray
    instruction: str
    reference_image: np.ndarray | None = None
    completion_image: np.ndarray | None = None
    reference_contact: tuple[float, float] | None = None
    reference_up: tuple[float, float, float] | None = None
    reference_forward: tuple[float, float, float] | None = None
    object_name: str | None = None
    image_size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        """Validate the fields."""
        _check_rgb("observation", self.observation)
        if not isinstance(self.instruction, str) or not self.instruction.strip():
            raise ValueError("instruction must be a non-empty string")
        if self.reference_image is not None:
            _check_rgb("reference_image", self.reference_image)
        if self.completion_image is not None:
            _check_rgb("completion_image", self.completion_image)
            if self.reference_image is None:
                raise ValueError("completion_image needs a reference_image")
        has_values = any(v is not None for v in (self.reference_contact, self.reference_up,
                                                 self.reference_forward))
        if has_values and self.reference_image is None:
            raise ValueError("reference values need a reference_image")
        if (self.reference_up is None) != (self.reference_forward is None):
            raise ValueError("give both reference_up and reference_forward, or neither")
        if self.reference_contact is not None:
            rc = tuple(float(x) for x in self.reference_contact)
            if len(rc) != 2 or not all(math.isfinite(x) and 0.0 <= x <= 1.0 for x in rc):
                raise ValueError(
                    f"reference_contact must be a normalised (row, col) in [0, 1], got "
                    f"{self.reference_contact!r}"
                )
            object.__setattr__(self, "reference_contact", (rc[0], rc[1]))
        object.__setattr__(self, "reference_up", _vec3("reference_up", self.reference_up))
        object.__setattr__(self, "reference_forward",
                           _vec3("reference_forward", self.reference_forward))
        if self.image_size is not None:
            hw = tuple(int(x) for x in self.image_size)
            if len(hw) != 2 or hw[0] <= 0 or hw[1] <= 0:
                raise ValueError(f"image_size must be a positive (H, W), got {self.image_size!r}")
            object.__setattr__(self, "image_size", (hw[0], hw[1]))

    @property
    def size(self) -> tuple[int, int]:
        """``(H, W)`` the answer's point is normalised by."""
        if self.image_size is not None:
            return self.image_size
        return int(self.observation.shape[0]), int(self.observation.shape[1])

    @property
    def images(self) -> list[np.ndarray]:
        """The images in prompt order: observation, reference (if any), completion (if any)."""
        out = [self.observation]
        if self.reference_image is not None:
            out.append(self.reference_image)
            if self.completion_image is not None:
                out.append(self.completion_image)
        return out


def _reference_text(inp: GenerationInput) -> str:
    if inp.reference_image is None:
        return (
            "No reference example is available for this task: infer the contact point and the "
            "gripper directions from the observation alone."
        )
    lines = [
        "The second image is a reference: a similar manipulation retrieved from a knowledge "
        "base, shown at the moment of contact. Its red dot marks where the suction gripper "
        "touched the object; the green arrow, when drawn, shows the gripper up direction and "
        "the blue arrow the gripper forward direction."
    ]
    if inp.completion_image is not None:
        lines.append(
            "The third image shows the same reference after the manipulation was completed, so "
            "you can see how the part moved."
        )
    if inp.reference_contact is not None:
        r, c = inp.reference_contact
        lines.append(f"In the reference, the contact point is ({_f2(r)}, {_f2(c)}).")
    if inp.reference_up is not None and inp.reference_forward is not None:
        u = ", ".join(_f2(x) for x in inp.reference_up)
        f = ", ".join(_f2(x) for x in inp.reference_forward)
        lines.append(
            f"The reference gripper up direction is [{u}] and its gripper forward direction is "
            f"[{f}]."
        )
    elif inp.reference_contact is not None:
        lines.append("The reference gripper directions are not known.")
    lines.append(
        "The reference is similar to the current scene but not identical: adapt its values to "
        "what you observe instead of copying them."
    )
    return " ".join(lines)


def build_prompt(inp: GenerationInput) -> tuple[str, list[np.ndarray]]:
    """The user text and the images (in the order the text names them) for one input.

    Args:
        inp: The input.

    Returns:
        ``(text, images)``: the instruction-following text (robot, task, images, reference
        values, conventions, output format) and the RGB images, observation first.
    """
    obj = (f" The object is a {inp.object_name.strip()}; it is in the first image even if it "
           "looks blurry or small." if inp.object_name and inp.object_name.strip() else "")
    text = "\n".join([
        "You control a robot arm whose end effector is a flying suction gripper: it can move "
        "freely, it attaches to a surface by suction at one contact point, and it then pulls "
        "the part it holds.",
        f"Task: {inp.instruction.strip().rstrip('.')}.{obj}",
        "The first image is the current camera observation.",
        _reference_text(inp),
        "Conventions. The contact point is (row, col) in the first image divided by the image "
        "height and width, so (0.00, 0.00) is the top-left corner and (1.00, 1.00) the "
        "bottom-right corner; it must lie on the part to be moved. Directions are unit 3D "
        "vectors in the camera frame: x points forward along the viewing direction, y to the "
        "left and z up. The gripper up direction is the approach direction of the suction cup, "
        "pointing into the surface, and the pull goes opposite to it; the gripper forward "
        "direction is perpendicular to the up direction.",
        "Answer with exactly one line in this format, every number with two decimals:",
        OUTPUT_TEMPLATE,
    ])
    return text, [np.ascontiguousarray(im) for im in inp.images]
