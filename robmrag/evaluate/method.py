"""RobMRAG as one method: retrieve a reference, refine it, generate the pose.

``RobMRAGMethod.predict(obs, episode)`` sees only what a robot would: the instruction text, the
observation RGB and the observed instance mask (the simulator's segmentation stands in for an
off-the-shelf instance segmenter). It never sees the target's category, part, normal or joint.

Generators (``MethodSpec.generator``, a name of :mod:`robmrag.generate.registry`), by kind:

- ``transfer``: the training-free transfer generator (:mod:`robmrag.generate.transfer`);
- ``mllm`` (``mllm``, ``mllm_lora``, ``qwen2vl``): an MLLM (the embedded small Qwen2-VL-class
  model, or any local Qwen2-VL checkpoint) prompted with the observation, the refined reference
  with its pose drawn, its completion frame and the reference values
  (:mod:`robmrag.generate.prompt`); with ``adapter`` it is the LoRA fine-tuned model of the
  All / Local settings.

2D-only references (robotic / Internet sources) have a contact pixel and an image-plane pull
arrow but no 3D directions; they skip refinement, and their directions are lifted by a fixed
rule: pull = normalise((-0.5, -d_col, -d_row)) in the camera frame (towards the camera and along
the arrow), up = -pull, forward orthogonal to up in the image plane.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robmrag.evaluate.reference_cache import CachedReference
from robmrag.sim.types import EpisodeSpec, Observation, PoseAction


@dataclass(frozen=True)
class MethodSpec:
    """What to run: a registered method (:mod:`robmrag.methods`) and its settings.

    Attributes:
        name: Row label, e.g. ``robmrag-transfer``.
        generator: RobMRAG's generator, a name of :mod:`robmrag.generate.registry`.
        retrieval: Overrides of the ``retrieval`` section (the ablation switches, top_n).
        refine_k: Overrides ``refine.k`` (the K sweep); ``None`` keeps the section's value.
        checkpoint: MLLM checkpoint folder (the embedded model or a local Qwen2-VL).
        adapter: LoRA adapter folder (fine-tuned settings), or ``None``.
        method: The registry name of the method (``robmrag`` or a baseline's).
        options: The method's own options (checked into its typed config).
        seed: The training seed whose weights a trained method loads (``None``: untrained).
    """

    name: str
    generator: str = "transfer"
    retrieval: dict = field(default_factory=dict)
    refine_k: int | None = None
    checkpoint: str | None = None
    adapter: str | None = None
    method: str = "robmrag"
    options: dict = field(default_factory=dict)
    seed: int | None = None


@dataclass
class RefView:
    """A KB simulation record seen as an RGB-D view (what refinement lifts)."""

    rgb: np.ndarray
    depth: np.ndarray
    object_mask: np.ndarray
    intrinsics: np.ndarray
    cam2world: np.ndarray
    points_cam: np.ndarray | None = None
    normals_cam: np.ndarray | None = None


def lift_arrow(arrow: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame (up, forward) from a 2D-only record's image-plane pull arrow."""
    d_row, d_col = arrow
    pull = np.array([-0.5, -d_col, -d_row], dtype=np.float64)
    pull /= np.linalg.norm(pull)
    up = -pull
    fwd = np.array([0.0, -d_row, d_col]) if abs(d_row) + abs(d_col) > 1e-6 else np.array([0, 0, 1.0])
    fwd = fwd - (fwd @ up) * up
    n = np.linalg.norm(fwd)
    fwd = fwd / n if n > 1e-6 else np.array([0.0, 0.0, 1.0])
    return up, fwd


def _foreground(img: np.ndarray, level: int = 245) -> np.ndarray:
    return np.any(img < level, axis=-1)


class IMDScorer:
    """``scorer(candidate_image, _target)``: the instance-matching distance of a rendered
    candidate to the query's masked dense cells (the IMD_k of refinement), its foreground the
    non-white pixels; :meth:`many` gives several candidates' distances from one dense call."""

    def __init__(self, dense: Any, feature_size: int, query_cells: Any) -> None:
        self.dense, self.feature_size, self.query_cells = dense, feature_size, query_cells

    def _square(self, img: np.ndarray) -> np.ndarray:
        from PIL import Image

        side = self.feature_size
        return img if img.shape[:2] == (side, side) else np.asarray(
            Image.fromarray(img).resize((side, side), Image.BILINEAR))

    def _distance(self, sq: np.ndarray, feats: np.ndarray) -> float:
        from robmrag.encoders import mask_to_grid
        from robmrag.retrieval.imd import instance_matching_distance, masked_cells

        fg = _foreground(sq)
        grid = mask_to_grid(fg, tuple(feats.shape[1:])) if fg.any() else None
        return float(instance_matching_distance(self.query_cells, masked_cells(feats, grid)))

    def many(self, imgs: Sequence[np.ndarray], _target: Any = None) -> list[float]:
        squares = [self._square(img) for img in imgs]
        feats = self.dense.features(squares)
        return [self._distance(sq, f) for sq, f in zip(squares, feats, strict=True)]

    def __call__(self, img: np.ndarray, _target: Any = None) -> float:
        return self.many([img])[0]


def imd_scorer(dense: Any, feature_size: int, query_cells: Any) -> IMDScorer:
    """The IMD_k scorer of a refinement (:class:`IMDScorer`)."""
    return IMDScorer(dense, feature_size, query_cells)


def batches_candidates(dense: Any) -> bool:
    """Whether a refinement scores its K + 1 candidates in one dense call: on a GPU, where one
    call of 7 pictures took 32 ms against 7 x 7.8 ms (H100), not on CPU, where it took 862 ms
    against 7 x 52 ms (2 cores; ``scripts/bench_encoder_parts.py``)."""
    return str(getattr(dense, "device", "cpu")).startswith("cuda")


def refine_view(P: Any, view: RefView, contact_px: tuple[float, float], up: np.ndarray,
                fwd: np.ndarray, query_cells: Any, offsets: Sequence[tuple[float, float]],
                dense: Any, feature_size: int, lifter: Any) -> Any:
    """Refine one reference view against the query (:func:`robmrag.refine.align.refine_reference`
    with the ``refine`` section's settings): the one rule for the in-worker and the served
    refinement."""
    from robmrag.refine.align import refine_reference

    centre = np.zeros(3) if P.refine.centre == "origin" else None
    scorer = imd_scorer(dense, feature_size, query_cells)
    return refine_reference(view, contact_px, up, fwd, None, scorer, offsets,
                            centre=centre, backend=P.refine.backend, reconstructor=lifter,
                            imd_many=scorer.many if batches_candidates(dense) else None)


def robmrag_part_names(P: Any, spec: MethodSpec) -> tuple[str, ...]:
    """The names of :func:`robmrag_parts`'s parts for ``spec``: the query encoders, the
    refinement and, for an MLLM generator run in-process (not the transfer generator, not one
    behind an OpenAI-compatible server), the generator."""
    from robmrag.generate.registry import pose_generator
    from robmrag.serve.inference import ENCODER_BATCH_METHODS

    names = (*ENCODER_BATCH_METHODS, "refine")
    if pose_generator(spec.generator).kind != "transfer" \
            and getattr(P.generator, "backend", None) != "openai":
        names += ("generate",)
    return names


def robmrag_parts(P: Any, spec: MethodSpec, only: Any = None) -> dict[str, Any]:
    """RobMRAG's neural parts for an inference service (built in the service process), those of
    :func:`robmrag_part_names` that ``only`` names where it is given: the query encoders
    (``text``, ``image``, ``dense``), the refinement (``refine``: an item is the keyword
    arguments of :func:`refine_view` but ``P``, ``dense`` and ``lifter``) and the generator
    (``generate``: an item is a :class:`robmrag.generate.prompt.GenerationInput`, a batch one
    left-padded generation). The refinement computes its IMD with the dense encoder, which is
    built for it also where ``only`` leaves the ``dense`` part out."""
    from robmrag.generate.registry import build_pose_generator
    from robmrag.refine.gaussians import RGBDLifter
    from robmrag.serve.inference import Part, encoder_parts

    names = [n for n in robmrag_part_names(P, spec) if only is None or n in only]
    encoders = P.encoders.as_dict()
    parts = encoder_parts({k: v for k, v in encoders.items()
                           if k in names or (k == "dense" and "refine" in names)})

    class _Dense:  # the dense part as an encoder, for the IMD of refinement (built on first use)
        device = "cpu"

        @staticmethod
        def features(batch: Any) -> Any:
            return _dense_part().fn(batch)

    def _dense_part() -> Part:
        if "dense" not in parts:
            parts["dense"] = encoder_parts({"dense": encoders["dense"]})["dense"]
        return parts["dense"]

    if "dense" in parts:
        _Dense.device = parts["dense"].device
    if "refine" in names:
        lifter = RGBDLifter(stride=P.refine.stride, backend=P.refine.backend)

        def refine(items: list[dict]) -> list[Any]:
            return [refine_view(P, dense=_Dense, lifter=lifter, **it) for it in items]

        from robmrag.refine.render import resolve_backend

        backend = str(resolve_backend(P.refine.backend))
        parts["refine"] = Part(refine, f"RGB-D Gaussian lifting + gsplat ({backend}) + dense IMD",
                               backend)
    if "generate" in names:
        gen = build_pose_generator(P, spec, lambda: _Dense)
        parts["generate"] = Part(gen.generate_batch, _generator_description(gen, spec),
                                 str(getattr(gen, "device", "cpu")))
    return {n: parts[n] for n in names}


def _generator_description(gen: Any, spec: MethodSpec) -> str:
    return (gen.describe() if hasattr(gen, "describe")
            else f"MLLM {spec.checkpoint}" + (f" + LoRA {spec.adapter}" if spec.adapter else "")
            + f", {gen.cfg.decoding} decoding")


class RemoteGenerator:
    """A pose generator served by an inference service (its ``generate`` part)."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def generate(self, inp: Any) -> Any:
        return self.client.call("generate", [inp])[0]

    def describe(self) -> str:
        return (self.client.info().get("generate", {}).get("describe", "")
                + " (served by the inference service)")


class RobMRAGMethod:
    """Retrieval -> refinement -> generation, built once per worker process.

    Args:
        P: The validated :class:`robmrag.config.Params`.
        spec: What to run.
        kb: A loaded :class:`robmrag.kb.KnowledgeBase` (default ``<data_dir>/kb``).
        service: A client of an inference service holding :func:`robmrag_parts`: the encoders,
            the refinement and an in-process MLLM generator are called there; the retrieval
            (over the KB's stored features), the transfer generator's matching and the pose
            drawing stay here.
    """

    def __init__(self, P: Any, spec: MethodSpec, kb: Any = None, service: Any = None) -> None:

        import robmrag.kb
        from robmrag.retrieval import method_retriever

        self.P, self.spec, self.service = P, spec, service
        from robmrag.config import kb_dir

        self.kb = kb if kb is not None else robmrag.kb.load(kb_dir(P))
        encoders = None
        if service is not None:
            from robmrag.serve.inference import remote_encoders

            encoders = remote_encoders(service)
        self.retriever = method_retriever(P, spec, self.kb, encoders=encoders)
        self.k = P.refine.k if spec.refine_k is None else spec.refine_k
        self.offsets = P.refine.active_offsets(self.k) if self.k <= len(P.refine.offsets) else None
        if self.offsets is None:
            raise ValueError(f"refine_k={self.k} but only {len(P.refine.offsets)} offsets listed")
        from robmrag.refine.gaussians import RGBDLifter

        # the reconstruction (the TRELLIS stand-in) with the profile's lifting stride; a served
        # method refines in the service, which has its own
        self.lifter = (RGBDLifter(stride=P.refine.stride, backend=P.refine.backend)
                       if service is None else None)
        self._dense = encoders["dense"] if encoders else None
        from robmrag.generate.registry import build_pose_generator, pose_generator

        self.generator_kind = pose_generator(spec.generator).kind
        self.generator: Any = (RemoteGenerator(service) if service is not None
                               and self.generator_kind != "transfer"
                               and "generate" in service.info()
                               else build_pose_generator(P, spec, self._dense_encoder))

    # ----------------------------------------------------------------------------- backends
    def _dense_encoder(self) -> Any:
        if self._dense is None:
            enc = self.retriever.encoders.get("dense")
            if enc is None:
                from robmrag.encoders import build_from_config

                enc = build_from_config("dense", self.P.encoders.as_dict()["dense"])
            self._dense = enc
        return self._dense

    def describe(self) -> dict[str, str]:
        """What it is and what it uses (:class:`robmrag.methods.Method`)."""
        from robmrag.methods.registry import get_method

        e = get_method("robmrag")
        return {"method": self.spec.name, "stands_in_for": e.stands_in_for,
                "differs": e.differs, **self.backends()}

    def backends(self) -> dict[str, str]:
        """Every backend this method uses, with the device it runs on ("auto" resolved), for
        reports."""
        from robmrag.refine.render import resolve_backend

        out = {f"encoder_{k}": f"{e.describe()} [{getattr(e, 'device', 'cpu')}]"
               for k, e in self.retriever.encoders.items()}
        out["generator"] = _generator_description(self.generator, self.spec)
        out["reconstruction"] = "RGB-D Gaussian lifting (stand-in for TRELLIS)"
        be = self.P.refine.backend
        out["renderer"] = f"gsplat ({be}: {resolve_backend(be)})"
        if self.service is not None:
            out["renderer"] += " (served by the inference service)"
        return out

    # ----------------------------------------------------------------------------- pieces
    def _ref_view(self, rec: Any) -> RefView:
        depth = self.kb.depth(rec)
        return RefView(rgb=self.kb.image(rec, "obs"), depth=depth,
                       object_mask=self.kb.image(rec, "mask"),
                       intrinsics=np.asarray(rec.intrinsics, dtype=np.float64),
                       cam2world=np.asarray(rec.cam2world, dtype=np.float64))

    def _refine(self, view: RefView, contact_px: tuple[float, float], up: np.ndarray,
                fwd: np.ndarray, query: Any) -> Any:
        """:func:`refine_view` here, or in the service when there is one."""
        item = {"view": view, "contact_px": contact_px, "up": up, "fwd": fwd,
                "query_cells": query.cells, "offsets": self.offsets,
                "feature_size": self.retriever.feature_size}
        if self.service is not None:
            return self.service.call("refine", [item])[0]
        return refine_view(self.P, dense=self._dense_encoder(), lifter=self.lifter, **item)

    def refinement_example(self, obs: Observation, episode: EpisodeSpec, out_path: Any) -> Any:
        """Retrieve for ``episode`` and refine the reference even below tau_IMD; draw the figure.

        Returns:
            The figure path, or ``None`` when the reference has no depth (2D-only) or no offsets.
        """
        from pathlib import Path

        from robmrag.refine.figures import plot_refinement

        q = self.retriever.query(episode.instruction, obs.rgb, obs.object_mask)
        res = self.retriever.retrieve(episode.instruction, obs.rgb, obs.object_mask, query=q)
        ref = res.reference
        if ref is None or not ref.has_3d or not self.offsets:
            return None
        view = self._ref_view(ref)
        pose = ((float(ref.contact_px[0]), float(ref.contact_px[1])), np.asarray(ref.up_cam),
                np.asarray(ref.forward_cam))
        rr = self._refine(view, *pose, q)
        return plot_refinement(view.rgb, pose, rr, obs.rgb, view.intrinsics, Path(out_path),
                               title=f"{episode.instruction!r}: reference {ref.record_id}, "
                                     f"K={len(self.offsets)}, chosen k={rr.chosen + 1 if rr.chosen >= 0 else 'original'}")

    def _cache_context(self) -> str:
        """The key part shared by every query of this method (:mod:`.reference_cache`)."""
        import dataclasses
        import hashlib
        from pathlib import Path

        from robmrag.evaluate.reference_cache import context_key
        from robmrag.evaluate.runner import EVALUATION_CODE

        index = Path(self.kb.root) / "index.parquet"
        return context_key({
            "retrieval": dataclasses.asdict(self.retriever.cfg),
            "encoders": dataclasses.asdict(self.P.encoders),
            "refine": dataclasses.asdict(self.P.refine), "offsets": self.offsets,
            "kb": hashlib.sha256(index.read_bytes()).hexdigest() if index.exists() else
            str(self.kb.root),
        }, EVALUATION_CODE)

    def _reference_cache(self) -> Any:
        if not hasattr(self, "_cache"):
            self._cache = None
            if self.P.base.reference_cache and getattr(self.kb, "root", None) is not None:
                from pathlib import Path

                from robmrag.evaluate.reference_cache import ReferenceCache

                self._cache = ReferenceCache(Path(self.P.base.data_dir) / "cache" / "references")
                self._cache_ctx = self._cache_context()
        return self._cache

    def condition(self, obs: Observation, episode: EpisodeSpec) -> CachedReference:
        """Retrieve a reference for the observation and refine it: what the generator is given
        besides the observation. Served from the reference cache when one is on and holds it
        (``info["reference_cache"]``: ``hit`` or ``miss``)."""
        from robmrag.evaluate.reference_cache import entry_key

        cache = self._reference_cache()
        key = None
        if cache is not None:
            key = entry_key(self._cache_ctx, episode.instruction, obs.rgb, obs.object_mask)
            got = cache.get(key)
            if got is not None:
                got.info["reference_cache"] = "hit"
                return got
        c = self._condition(obs, episode)
        if cache is not None and key is not None:
            cache.put(key, c)
            c.info["reference_cache"] = "miss"
        return c

    def _condition(self, obs: Observation, episode: EpisodeSpec) -> CachedReference:
        info: dict[str, Any] = {}
        t0 = time.perf_counter()
        q = self.retriever.query(episode.instruction, obs.rgb, obs.object_mask)
        res = self.retriever.retrieve(episode.instruction, obs.rgb, obs.object_mask, query=q)
        tr = res.trace
        info.update(priority=tr.priority, reference_id=tr.reference_id,
                    reference_source=tr.reference_source, needs_refinement=res.needs_refinement,
                    retrieval_decision=tr.decision, retrieval_ms=tr.timings_ms.get("total"),
                    retrieval_parts_ms={k: round(v, 2) for k, v in tr.timings_ms.items()
                                        if k != "total"})
        ref = res.reference
        info["reference_category"] = None if ref is None else ref.category
        t1 = time.perf_counter()
        out = CachedReference(reference_id=None if ref is None else ref.record_id, info=info)
        if ref is not None:
            ref_px = (float(ref.contact_px[0]), float(ref.contact_px[1]))
            if ref.has_3d:
                up, fwd = np.asarray(ref.up_cam), np.asarray(ref.forward_cam)
            else:
                up, fwd = lift_arrow(ref.arrow)
                info["directions"] = "lifted from the 2D arrow (2D-only reference)"
            info["refined_view"] = -1
            if ref.has_3d and res.needs_refinement and self.offsets:
                rr = self._refine(self._ref_view(ref), ref_px, up, fwd, q)
                info.update(refined_view=rr.chosen, imd_original=rr.imd_original,
                            imd_best=min([rr.imd_original, *rr.imds]) if rr.imds else None,
                            refine_ms=rr.timings.get("total", 0.0) * 1000.0,
                            refine_parts_ms={k: round(v * 1000.0, 2) for k, v in
                                             rr.timings.items() if k != "total"})
                if rr.chosen >= 0:
                    out.image = np.asarray(rr.image)
                ref_px, up, fwd = rr.contact_px, np.asarray(rr.up_cam), np.asarray(rr.fwd_cam)
            elif ref.has_3d and res.needs_refinement:
                info["refine_note"] = "K = 0: no refinement"
            out.contact_px = (float(ref_px[0]), float(ref_px[1]))
            out.up = tuple(float(x) for x in up)  # type: ignore[assignment]
            out.fwd = tuple(float(x) for x in fwd)  # type: ignore[assignment]
        info["retrieval_total_ms"] = (t1 - t0) * 1000.0
        info["refine_total_ms"] = (time.perf_counter() - t1) * 1000.0
        return out

    def _views(self, ref: Any, c: CachedReference) -> dict[str, Any]:
        """The retrieved reference with its pose and the refined view with the transferred one
        (``None`` when refinement kept the original), for the evaluation gallery."""
        if ref.has_3d:
            up0, fwd0 = tuple(map(float, ref.up_cam)), tuple(map(float, ref.forward_cam))
        else:
            up0, fwd0 = (tuple(map(float, v)) for v in lift_arrow(ref.arrow))
        return {"reference_rgb": self.kb.image(ref, "obs"),
                "reference_pose": ((float(ref.contact_px[0]), float(ref.contact_px[1])), up0,
                                   fwd0),
                "reference_intrinsics": np.asarray(ref.intrinsics, dtype=np.float64),
                "refined_rgb": c.image,
                "refined_pose": (c.contact_px, c.up, c.fwd) if c.image is not None else None}

    def predict(self, obs: Observation, episode: EpisodeSpec) -> tuple[PoseAction | None, dict]:
        """The method's pose for one observation, and what it did (for the evaluation row).
        :attr:`last_views` keeps the reference and refined views of this prediction."""
        from robmrag.refine.align import draw_pose

        if not hasattr(self, "_backends"):
            self._backends = self.backends()
        info: dict[str, Any] = {"method": self.spec.name, "backends": self._backends}
        t0 = time.perf_counter()
        c = self.condition(obs, episode)
        info.update(c.info)
        ref = None if c.reference_id is None else self.kb.get(c.reference_id)
        ref_img = ref_px = up = fwd = None
        suc = None
        self.last_views: dict[str, Any] = {}
        if ref is not None:
            ref_img = c.image if c.image is not None else self.kb.image(ref, "obs")
            if "suc" in ref.images:
                suc = self.kb.image(ref, "suc")
            ref_px, up, fwd = c.contact_px, np.asarray(c.up), np.asarray(c.fwd)
            self.last_views = self._views(ref, c)
        t2 = time.perf_counter()
        action: PoseAction | None = None
        if self.generator_kind == "transfer":
            if ref is None:
                info["error"] = "no reference: the transfer generator has nothing to transfer"
            else:
                tres = self.generator.generate(obs.rgb, obs.object_mask, ref_img, ref_px,
                                               tuple(up), tuple(fwd))
                action = tres.action
                info["match_similarity"] = tres.similarity
                if tres.error:
                    info["error"] = tres.error
        else:
            from robmrag.generate.prompt import GenerationInput

            drawn = None
            if ref is not None:
                drawn = draw_pose(ref_img, ref_px, up, fwd, obs.intrinsics)
            h, w = obs.rgb.shape[:2]
            inp = GenerationInput(
                observation=obs.rgb, instruction=episode.instruction, reference_image=drawn,
                completion_image=suc if ref is not None else None,
                reference_contact=None if ref is None else (ref_px[0] / h, ref_px[1] / w),
                reference_up=None if up is None else tuple(map(float, up)),
                reference_forward=None if fwd is None else tuple(map(float, fwd)))
            g = self.generator.generate(inp)
            info["answer"] = g.text
            info["parse_ok"] = g.parse.ok
            if g.parse.ok:
                action = g.parse.action
            else:
                info["error"] = f"unparseable answer: {g.parse.error}"
        info["generate_ms"] = (time.perf_counter() - t2) * 1000.0
        # on a cache hit the retrieval and refinement times are those of the run that computed
        # them; predict_ms is this call's (the cache read instead)
        info["predict_ms"] = (time.perf_counter() - t0) * 1000.0
        return action, info
