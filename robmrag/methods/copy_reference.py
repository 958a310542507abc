"""Copy the retrieved reference's pose: retrieval with nothing after it.

The cascade (text, visual filter, IMD; no refinement) picks a reference and its contact pixel
(scaled to the observation's size) and camera-frame directions are used as they are. Against
RobMRAG's rows this measures what correspondence, refinement and generation add to retrieval;
against ``random_reference`` what retrieval adds to copying.
"""

from __future__ import annotations

from typing import Any

from robmrag.methods.baselines import (
    _Base,
    _kb,
    encoder_part_names,
    encoder_parts_of,
    served_encoders,
)
from robmrag.methods.registry import NoOptions, register_method
from robmrag.sim.types import EpisodeSpec, Observation, PoseAction


class CopyReference(_Base):
    """The retrieved reference's contact pixel and directions, copied (module docstring)."""

    def __init__(self, P: Any, spec: Any, service: Any = None) -> None:
        super().__init__(P, spec, "copy_reference")
        from robmrag.retrieval import method_retriever

        self.kb = _kb(P)
        self.retriever = method_retriever(P, spec, self.kb, encoders=served_encoders(service))

    def backends(self) -> dict[str, str]:
        out = {f"encoder_{k}": e.describe() for k, e in self.retriever.encoders.items()}
        out["generator"] = "none: the reference's pose copied"
        return out

    def predict(self, obs: Observation, episode: EpisodeSpec) -> tuple[PoseAction | None, dict]:
        from robmrag.evaluate.method import lift_arrow

        res = self.retriever.retrieve(episode.instruction, obs.rgb, obs.object_mask)
        ref = res.reference
        info = self.info(priority=res.trace.priority, reference_id=res.trace.reference_id,
                         reference_source=res.trace.reference_source,
                         reference_category=None if ref is None else ref.category)
        if ref is None:
            return None, {**info, "error": "no reference"}
        h, w = obs.rgb.shape[:2]
        rh, rw = self.kb.image(ref, "obs").shape[:2]
        px = (float(ref.contact_px[0]) * h / rh, float(ref.contact_px[1]) * w / rw)
        if ref.has_3d:
            up, fwd = tuple(ref.up_cam), tuple(ref.forward_cam)
        else:
            up, fwd = (tuple(v) for v in lift_arrow(ref.arrow))
        return PoseAction(px, tuple(map(float, up)), tuple(map(float, fwd))), info


@register_method("copy_reference",
                 summary="the retrieved reference's contact pixel and directions, copied",
                 stands_in_for="nearest-reference pose copying: retrieval with no "
                               "correspondence, refinement or generation",
                 differs="not a published method; RobMRAG's own retrieval",
                 parts=encoder_parts_of,
                 part_names=encoder_part_names)
def _copy_reference(P: Any, spec: Any, cfg: NoOptions, service: Any = None) -> CopyReference:
    return CopyReference(P, spec, service)
