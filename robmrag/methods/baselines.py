"""The training-free baselines of Table 1 (the learned ones live beside them, see
:mod:`robmrag.methods`): each sees only the observation (RGB, depth, camera, the instance mask)
and the instruction, and says in :meth:`describe` what it stands in for.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from robmrag.methods.registry import NoOptions, register_method
from robmrag.sim.oracle import naive_action, orthogonal_forward
from robmrag.sim.types import EpisodeSpec, Observation, PoseAction


def _rng(episode: EpisodeSpec, salt: int) -> np.random.Generator:
    """A method's randomness: its own stream of the episode's seed."""
    return np.random.default_rng([int(episode.seed), salt])


class _Base:
    """Shared plumbing: the spec, and the ``describe`` dict of the registry entry."""

    def __init__(self, P: Any, spec: Any, entry_name: str) -> None:
        from robmrag.methods.registry import get_method

        self.P, self.spec = P, spec
        self.entry = get_method(entry_name)

    def describe(self) -> dict[str, str]:
        return {"method": self.spec.name, "stands_in_for": self.entry.stands_in_for,
                "differs": self.entry.differs, **self.backends()}

    def backends(self) -> dict[str, str]:
        return {"generator": self.entry.summary}

    def info(self, **kw: Any) -> dict[str, Any]:
        return {"method": self.spec.name, "backends": self.backends(), **kw}


# ---------------------------------------------------------------------------------- the floor
class RandomPixel(_Base):
    """A random object pixel, pulled toward the camera (``up = +x`` of the camera)."""

    def predict(self, obs: Observation, episode: EpisodeSpec) -> tuple[PoseAction | None, dict]:
        return naive_action(obs, _rng(episode, 104729)), self.info()


@register_method("random_pixel", summary="a random object pixel, pulled toward the camera",
                 stands_in_for="a floor: no method at all",
                 differs="no model; the pull direction is the viewing direction")
def _random_pixel(P: Any, spec: Any, cfg: NoOptions) -> RandomPixel:
    return RandomPixel(P, spec, "random_pixel")


# ---------------------------------------------------------------------------------- geometry
@dataclass(frozen=True)
class DepthHeuristicConfig:
    """Options of ``depth_heuristic``.

    Attributes:
        window: Side of the box a pixel's protrusion is measured against (pixels).
        top_fraction: The contact is drawn among this top share of protruding object pixels.
    """

    window: int = 15
    top_fraction: float = 0.02


class DepthHeuristic(_Base):
    """No learning: the contact where the object stands out most toward the camera (handles,
    knobs and tabs stand out), pulled along the surface normal estimated from the depth there."""

    def __init__(self, P: Any, spec: Any, cfg: DepthHeuristicConfig) -> None:
        super().__init__(P, spec, "depth_heuristic")
        self.cfg = cfg

    def predict(self, obs: Observation, episode: EpisodeSpec) -> tuple[PoseAction | None, dict]:
        from robmrag.methods.geometry import depth_normals, protrusion

        normals = depth_normals(obs)
        has_n = np.linalg.norm(normals, axis=-1) > 0.5
        prot = np.where(has_n, protrusion(obs, self.cfg.window), -np.inf)
        rows, cols = np.nonzero(np.isfinite(prot) & obs.object_mask)
        if not len(rows):
            return None, self.info(error="no object pixel with a depth normal")
        vals = prot[rows, cols]
        k = max(1, int(round(self.cfg.top_fraction * len(vals))))
        top = np.argsort(-vals, kind="stable")[:k]
        i = int(top[_rng(episode, 7).integers(len(top))])
        r, c = int(rows[i]), int(cols[i])
        up = -normals[r, c]
        fwd = orthogonal_forward(up, _rng(episode, 8))
        return (PoseAction((float(r), float(c)), tuple(map(float, up)), tuple(map(float, fwd))),
                self.info(protrusion_m=float(prot[r, c])))


@register_method("depth_heuristic", config=DepthHeuristicConfig,
                 summary="the most protruding object pixel of the depth image, pulled along its "
                         "depth-estimated normal",
                 stands_in_for="a geometry heuristic with no learning",
                 differs="depth image only; normals from depth, not from the renderer")
def _depth_heuristic(P: Any, spec: Any, cfg: DepthHeuristicConfig) -> DepthHeuristic:
    return DepthHeuristic(P, spec, cfg)


# ---------------------------------------------------------------------------------- transfer
def _kb(P: Any) -> Any:
    import robmrag.kb
    from robmrag.config import kb_dir

    return robmrag.kb.load(kb_dir(P))


def encoder_parts_of(P: Any, spec: Any, only: Any = None) -> dict[str, Any]:
    """The served parts of the retrieval and transfer baselines: the ``encoders`` section's
    query encoders (``serve.mode: service``, :mod:`robmrag.serve.method`), those in ``only``
    where it is given."""
    from robmrag.serve.inference import encoder_parts

    return encoder_parts({k: v for k, v in P.encoders.as_dict().items()
                          if only is None or k in only})


def encoder_part_names(P: Any, spec: Any) -> tuple[str, ...]:
    """The names of :func:`encoder_parts_of`'s parts."""
    from robmrag.serve.inference import ENCODER_BATCH_METHODS

    return tuple(ENCODER_BATCH_METHODS)


def served_encoders(service: Any) -> dict[str, Any] | None:
    """A method's encoders in the inference service of ``service`` (a client), or ``None``
    (each worker builds its own)."""
    if service is None:
        return None
    from robmrag.serve.inference import remote_encoders

    return remote_encoders(service)


class RandomReference(_Base):
    """The transfer generator fed a random simulation record of the KB (seeded per episode)
    instead of the retrieved one: what retrieval adds."""

    def __init__(self, P: Any, spec: Any, service: Any = None) -> None:
        super().__init__(P, spec, "random_reference")
        from robmrag.encoders import build_from_config
        from robmrag.generate.transfer import TransferGenerator

        self.kb = _kb(P)
        self.records = [r for r in self.kb.records if r.has_3d]
        served = served_encoders(service)
        self.transfer = TransferGenerator(served["dense"] if served else build_from_config(
            "dense", P.encoders.as_dict()["dense"]))

    def backends(self) -> dict[str, str]:
        return {"generator": self.transfer.describe(), "reference": "a random KB sim record"}

    def predict(self, obs: Observation, episode: EpisodeSpec) -> tuple[PoseAction | None, dict]:
        if not self.records:
            return None, self.info(error="no simulation record in the KB")
        ref = self.records[int(_rng(episode, 11).integers(len(self.records)))]
        t = self.transfer.generate(obs.rgb, obs.object_mask, self.kb.image(ref, "obs"),
                                   (float(ref.contact_px[0]), float(ref.contact_px[1])),
                                   tuple(ref.up_cam), tuple(ref.forward_cam))
        return t.action, self.info(reference_id=ref.record_id, reference_category=ref.category,
                                   reference_source=ref.source, match_similarity=t.similarity,
                                   **({"error": t.error} if t.error else {}))


@register_method("random_reference",
                 summary="the transfer generator fed a random KB simulation record",
                 stands_in_for="RobMRAG without retrieval (what retrieval adds)",
                 differs="no retrieval, no refinement", parts=encoder_parts_of,
                 part_names=encoder_part_names)
def _random_reference(P: Any, spec: Any, cfg: NoOptions,
                      service: Any = None) -> RandomReference:
    return RandomReference(P, spec, service)


class RAMStyle(_Base):
    """Retrieve a reference (the cascade: text, visual filter, IMD; no 3D refinement), carry its
    contact over by dense correspondence, and lift the pull to 3D with the target's depth: of
    the candidate directions (plus and minus the depth normal at the contact, and the camera's
    axes) the one whose image-plane projection agrees best with the reference's 2D pull arrow."""

    def __init__(self, P: Any, spec: Any, service: Any = None) -> None:
        super().__init__(P, spec, "ram")

        from robmrag.generate.transfer import TransferGenerator
        from robmrag.retrieval import method_retriever

        self.kb = _kb(P)
        self.retriever = method_retriever(P, spec, self.kb, encoders=served_encoders(service))
        dense = self.retriever.encoders.get("dense")
        if dense is None:
            from robmrag.encoders import build_from_config

            dense = build_from_config("dense", P.encoders.as_dict()["dense"])
        self.transfer = TransferGenerator(dense)

    def backends(self) -> dict[str, str]:
        out = {f"encoder_{k}": e.describe() for k, e in self.retriever.encoders.items()}
        out["generator"] = ("RAM-style: dense correspondence + depth-lifted pull direction "
                            f"({self.transfer.dense.describe()})")
        return out

    def predict(self, obs: Observation, episode: EpisodeSpec) -> tuple[PoseAction | None, dict]:
        from robmrag.kb.sketch import projected_arrow
        from robmrag.methods.geometry import depth_normals

        res = self.retriever.retrieve(episode.instruction, obs.rgb, obs.object_mask)
        ref = res.reference
        info = self.info(priority=res.trace.priority, reference_id=res.trace.reference_id,
                         reference_source=res.trace.reference_source,
                         reference_category=None if ref is None else ref.category)
        if ref is None:
            return None, {**info, "error": "no reference"}
        ref_px = (float(ref.contact_px[0]), float(ref.contact_px[1]))
        t = self.transfer.generate(obs.rgb, obs.object_mask, self.kb.image(ref, "obs"), ref_px,
                                   (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
        if t.action is None:
            return None, {**info, "error": t.error}
        r, c = (int(round(x)) for x in t.action.contact_px)
        arrow = np.asarray(ref.arrow, dtype=np.float64)  # the reference's 2D pull (d_row, d_col)
        n = depth_normals(obs)[r, c]
        cands = [v for v in (n, -n, *np.eye(3), *(-np.eye(3))) if np.linalg.norm(v) > 0.5]
        depth = float(obs.depth[r, c]) or 1.0
        best, score = None, -np.inf
        for v in cands:
            d2, ratio = projected_arrow((r, c), depth, obs.intrinsics, v)
            s = float(np.dot(d2, arrow)) * ratio + (0.5 if v is n else 0.0) * (ratio < 0.2)
            if s > score:
                best, score = v, s
        pull = np.asarray(best, dtype=np.float64)
        up = -pull / np.linalg.norm(pull)
        fwd = orthogonal_forward(up, _rng(episode, 13))
        return (PoseAction((float(r), float(c)), tuple(map(float, up)), tuple(map(float, fwd))),
                {**info, "match_similarity": t.similarity})


@register_method("ram", summary="retrieval, dense correspondence and a depth-lifted pull",
                 stands_in_for="RAM (Kuang et al. 2024)",
                 differs="EfficientNet-Lite0 features for DIFT/SD; the project's cascade for its "
                         "unreleased retrieval; direction from the depth normal and the camera "
                         "axes instead of GSNet grasps and normal clusters",
                 parts=encoder_parts_of,
                 part_names=encoder_part_names)
def _ram(P: Any, spec: Any, cfg: NoOptions, service: Any = None) -> RAMStyle:
    return RAMStyle(P, spec, service)
