"""3D-aware pose refinement (the paper's "3D-Aware Pose Refinement", PROTOCOL.md §5.4).

The reference object is turned into 3D Gaussians (:mod:`.gaussians`; the embedded
:class:`RGBDLifter` lifts the reference RGB-D view and stands in for the paper's TRELLIS), rendered
under K small rotations about its centre (:mod:`.render`: gsplat on CUDA, a fast PyTorch path on
CPU), and the view with the lowest IMD against the target keeps its transferred contact pose
(:mod:`.align`). Retrieval and the IMD itself live elsewhere: :func:`refine_reference` takes an
``imd_fn`` callable.
"""

from robmrag.refine.align import (
    DEFAULT_OFFSETS,
    RefinementResult,
    candidate_rotations,
    draw_pose,
    refine_reference,
    transform_pose,
)
from robmrag.refine.gaussians import Gaussians, Reconstructor, RGBDLifter
from robmrag.refine.render import RenderResult, compare_backends, render

__all__ = [
    "DEFAULT_OFFSETS",
    "Gaussians",
    "Reconstructor",
    "RGBDLifter",
    "RefinementResult",
    "RenderResult",
    "candidate_rotations",
    "compare_backends",
    "draw_pose",
    "refine_reference",
    "render",
    "transform_pose",
]
