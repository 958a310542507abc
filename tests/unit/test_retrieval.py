"""Tests of robmrag.retrieval: each level of the cascade, thresholds, switches, traces and IMD.

The KB is an in-memory :class:`~robmrag.retrieval.synthetic.SyntheticKB` of a few records with
tiny 48x48 images. Text features come from the real embedded MiniLM (so the dense fallback is a
real semantic search); the global-image and dense encoders are small deterministic numpy stand-ins
(colour statistics; per-pixel colour features) so that the visual and IMD levels are exact and
fast.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from robmrag.errors import ConfigError
from robmrag.retrieval import RetrievalConfig, Retriever, instance_matching_distance, masked_cells
from robmrag.retrieval.imd import foreground_cells
from robmrag.retrieval.synthetic import SyntheticKB, make_record, random_kb
from robmrag.retrieval.text import SparseIndex, stem, tokenize

S = 48  # image side
G = 12  # dense grid side (stride 4)


class ColourImageEncoder:
    """Global feature: unit mean-colour vector plus a constant (cosine ~ colour similarity)."""

    name, dim, device = "colour", 4, "cpu"

    def encode(self, images: Sequence[np.ndarray]) -> np.ndarray:
        f = np.array([[*np.asarray(i, np.float32).reshape(-1, 3).mean(0) / 255.0, 0.2]
                      for i in images], np.float32)
        return f / np.linalg.norm(f, axis=1, keepdims=True)

    def describe(self) -> str:
        return "mean colour (test stand-in)"


class ColourDenseEncoder:
    """Dense feature: per-cell mean colour plus a constant channel, unit-normalised."""

    name, dim, device, stride = "colour-dense", 4, "cpu", S / G

    def features(self, images: Sequence[np.ndarray]) -> np.ndarray:
        out = []
        for im in images:
            a = np.asarray(im, np.float32).reshape(G, S // G, G, S // G, 3).mean((1, 3)) / 255.0
            f = np.concatenate([a, np.full((G, G, 1), 0.2, np.float32)], axis=2).transpose(2, 0, 1)
            out.append(f / np.linalg.norm(f, axis=0, keepdims=True))
        return np.stack(out).astype(np.float32)

    def describe(self) -> str:
        return "cell colour (test stand-in)"


def _scene(colour: Sequence[int], box: tuple[int, int, int, int],
           bg: Sequence[int] = (255, 255, 255)) -> tuple[np.ndarray, np.ndarray]:
    img = np.empty((S, S, 3), np.uint8)
    img[:] = bg
    m = np.zeros((S, S), bool)
    r0, r1, c0, c1 = box
    m[r0:r1, c0:c1] = True
    img[m] = colour
    return img, m


# (record id, source, category, object name, instruction, semantic, colour)
SPECS = [
    ("sim/Refrigerator/a", "sim", "Refrigerator", "refrigerator", "open the door of the fridge",
     "door", (200, 40, 40)),
    ("sim/Refrigerator/b", "sim", "Refrigerator", "refrigerator",
     "swing open the door of the refrigerator", "door", (40, 40, 200)),
    ("sim/StorageFurniture/a", "sim", "StorageFurniture", "cabinet",
     "pull open the top drawer of the cabinet", "drawer", (40, 160, 40)),
    ("sim/Box/a", "sim", "Box", "box", "lift the lid of the box", "lid", (160, 120, 60)),
    ("sim/Door/a", "sim", "Door", "door", "open the door of the room door", "door",
     (90, 90, 90)),
    ("sim/Microwave/a", "sim", "Microwave", "microwave", "open the door of the microwave",
     "door", (30, 30, 30)),
    ("internet-standin/Toilet/a", "internet-standin", "Toilet", "toilet",
     "lift the lid of the toilet", "lid", (220, 220, 120)),
    ("robotic-standin/Scissors/a", "robotic-standin", "Scissors", "scissors",
     "open the blades of the scissors", "blade", (120, 30, 160)),
]


@pytest.fixture(scope="module")
def text_encoder() -> Any:
    from robmrag.encoders import build_text_encoder

    return build_text_encoder("minilm", device="cpu")


@pytest.fixture(scope="module")
def kb(text_encoder: Any) -> SyntheticKB:
    recs, imgs, masks = [], {}, {}
    for k, (rid, src, cat, obj, ins, sem, col) in enumerate(SPECS):
        recs.append(make_record(rid, src, cat, obj, ins, sem, size=S))
        box = (8 + k % 3, 32 + k % 3, 10, 30 + 2 * (k % 4))
        bg = (255, 255, 255) if src == "sim" else (200, 230, 250)
        imgs[rid], masks[rid] = _scene(col, box, bg)
    dense = ColourDenseEncoder().features([imgs[r.record_id] for r in recs])
    image = ColourImageEncoder().encode([imgs[r.record_id] for r in recs])
    feats = {
        "text_instruction": text_encoder.encode([r.instruction for r in recs]),
        "text_object": text_encoder.encode([r.object_name for r in recs]),
        "image_obs": image, "image_ctc": image, "dense_obs": dense.astype(np.float16),
    }

    def images(rec: Any, kind: str) -> np.ndarray:
        if kind == "mask":
            if "mask" not in rec.images:
                raise KeyError("2D-only record has no mask")
            return masks[rec.record_id]
        return imgs[rec.record_id]

    return SyntheticKB(recs, feats, images, (G, G), feature_size=S)


def _retriever(kb: SyntheticKB, text_encoder: Any, **kw: Any) -> Retriever:
    return Retriever(kb, None, RetrievalConfig(**kw), encoders={
        "text": text_encoder, "image": ColourImageEncoder(), "dense": ColourDenseEncoder()})


@pytest.fixture(scope="module")
def retriever(kb: SyntheticKB, text_encoder: Any) -> Retriever:
    return _retriever(kb, text_encoder)


def _red_fridge() -> tuple[np.ndarray, np.ndarray]:
    return _scene((200, 40, 40), (8, 32, 10, 30))


# ----------------------------------------------------------------------------- config
def test_config_validates_and_params_carry_it() -> None:
    from robmrag.config import params_from_dict

    assert params_from_dict({}).retrieval == RetrievalConfig()
    with pytest.raises(ConfigError, match="retrieval.top_n"):
        RetrievalConfig(top_n=0)
    with pytest.raises(ConfigError, match="retrieval.tau_den"):
        RetrievalConfig(tau_den=1.5)
    with pytest.raises(ConfigError, match="retrieval.external_sources"):
        RetrievalConfig(sim_sources=("sim",), external_sources=("sim",))
    with pytest.raises(ConfigError, match="retrieval.imd_reduce"):
        params_from_dict({"retrieval": {"imd_reduce": "max"}})
    with pytest.raises(ConfigError, match="retrieval.tau_imdd"):
        params_from_dict({"retrieval": {"tau_imdd": 1.0}})


# ----------------------------------------------------------------------------- sparse
def test_tokenize_and_stem() -> None:
    assert stem("drawers") == "drawer" and stem("boxes") == "box" and stem("glass") == "glass"
    assert stem("batteries") == "battery"
    toks = tokenize("Open the Fridge's doors!")
    assert [t.text for t in toks] == ["open", "the", "fridge", "door"]
    assert [t.possessive for t in toks] == [False, False, True, False]


def test_sparse_rule_plural_synonym_part_words_and_longest_name() -> None:
    idx = SparseIndex({"refrigerator": ["refrigerator", "fridge"], "door": ["door", "room door"],
                       "microwave": ["microwave", "microwave oven"], "bottle": ["bottle"],
                       "dispenser": ["dispenser", "pump bottle"]},
                      part_words={"door", "lid", "pump"})
    assert idx.match("open the fridges").winners == ["refrigerator"]  # plural + synonym
    m = idx.match("open the door of the fridge")
    assert m.winners == ["refrigerator"]
    assert m.rejected[0]["name"] == "door"
    assert idx.match("open the fridge's door").winners == ["refrigerator"]
    assert idx.match("open the door").winners == ["door"]  # a part word alone names the object
    assert idx.match("open the door of the room door").winners == ["door"]
    assert idx.match("open the door of the oven").winners == []  # no 'oven' object, 'door' = part
    assert idx.match("open the microwave oven").winners == ["microwave"]
    assert idx.match("pull up the pump of the pump bottle").winners == ["dispenser"]
    assert idx.match("lift the lid of the kettle").winners == []
    assert idx.match("open the fridge").groups[0][1] > 0  # BM25 score of the match


def test_priority1_sparse_match(retriever: Retriever) -> None:
    img, m = _red_fridge()
    res = retriever.retrieve("pull the doors of the fridge open", img, m)
    assert res.trace.priority == 1
    assert res.reference.object_name == "refrigerator"
    sp = res.trace.levels["sparse"]
    assert sp["winners"] == ["refrigerator"] and sp["groups"][0]["bm25"] > 0
    cands = res.trace.levels["text"]["candidates"]
    assert {c["object_name"] for c in cands} == {"refrigerator"}
    assert all(c["source"] == "sim" for c in cands)
    # the red fridge wins over the blue one at the visual and IMD levels
    assert res.reference.record_id == "sim/Refrigerator/a"
    assert res.scores["imd"] == pytest.approx(0.0, abs=2e-3)


# ----------------------------------------------------------------------------- dense levels
def test_priority2_dense_picks_the_semantically_closest_object(kb: SyntheticKB,
                                                               text_encoder: Any) -> None:
    r = _retriever(kb, text_encoder, tau_den=0.3)
    img, m = _red_fridge()
    res = r.retrieve("pull out the top drawer of the nightstand", img, m)
    assert res.trace.priority == 2
    assert "sparse" in res.trace.levels and not res.trace.levels["sparse"]["matched"]
    d = res.trace.levels["dense"]
    assert d["groups"][0]["object_name"] == "cabinet"
    assert d["best_cosine"] >= 0.3
    assert res.reference.object_name == "cabinet"


def test_priority3_cross_source_below_tau_den(kb: SyntheticKB, text_encoder: Any) -> None:
    img, m = _scene((220, 220, 120), (8, 32, 10, 30), (200, 230, 250))
    r = _retriever(kb, text_encoder, tau_den=0.99)
    res = r.retrieve("lift the seat of the toilet", img, m)
    tr = res.trace
    assert tr.priority == 3
    assert tr.levels["dense"]["best_cosine"] < 0.99 and tr.levels["dense"]["below_tau_den"]
    assert tr.levels["cross_source"]["groups"][0]["object_name"] == "toilet"
    assert res.reference.source == "internet-standin"
    # a 2D-only reference never goes to refinement, and the trace says so
    assert res.needs_refinement is False
    assert "2D-only" in tr.refinement_note
    # with the cross-source level off, the priority-2 candidates are kept
    r2 = _retriever(kb, text_encoder, tau_den=0.99, use_cross_source=False)
    res2 = r2.retrieve("lift the seat of the toilet", img, m)
    assert res2.trace.priority == 2 and res2.reference.source == "sim"
    assert any("tau_den" in n for n in res2.trace.notes)


# ----------------------------------------------------------------------------- IMD
def test_imd_properties_and_mask() -> None:
    enc = ColourDenseEncoder()
    a_img, a_m = _scene((200, 40, 40), (8, 32, 10, 30))
    b_img, b_m = _scene((40, 40, 200), (8, 32, 10, 30))
    fa, fb = enc.features([a_img, b_img])
    from robmrag.encoders import mask_to_grid

    ga, gb = mask_to_grid(a_m, (G, G)), mask_to_grid(b_m, (G, G))
    qa = masked_cells(fa, ga)
    assert instance_matching_distance(qa, qa) == pytest.approx(0.0, abs=1e-6)
    assert instance_matching_distance(qa, masked_cells(fb, gb)) > 0.05
    # the sum form is the mean times the number of mask cells
    d_mean = instance_matching_distance(qa, masked_cells(fb, gb), "mean")
    d_sum = instance_matching_distance(qa, masked_cells(fb, gb), "sum")
    assert d_sum == pytest.approx(d_mean * len(qa), rel=1e-5)
    # the mask is respected: changing pixels outside both masks changes nothing ...
    a2 = a_img.copy()
    a2[40:, 40:] = (0, 255, 0)
    qa2 = masked_cells(enc.features([a2])[0], ga)
    assert instance_matching_distance(qa2, masked_cells(fb, gb)) == pytest.approx(d_mean)
    # ... while without the reference mask, the red object in the background would match
    b3 = b_img.copy()
    b3[36:, :] = (200, 40, 40)
    f3 = enc.features([b3])[0]
    assert instance_matching_distance(qa, masked_cells(f3, gb)) == pytest.approx(d_mean)
    assert instance_matching_distance(qa, masked_cells(f3, None)) < d_mean


def test_foreground_estimate_of_2d_images() -> None:
    img, m = _scene((120, 30, 160), (8, 32, 10, 30), (200, 230, 250))
    fg = foreground_cells(img, (G, G))
    from robmrag.encoders import mask_to_grid

    assert fg is not None and (fg == mask_to_grid(m, (G, G))).mean() > 0.9
    assert foreground_cells(np.full((S, S, 3), 128, np.uint8), (G, G)) is None  # whole image


def test_tau_imd_decides_refinement(kb: SyntheticKB, text_encoder: Any) -> None:
    img, m = _scene((200, 60, 60), (8, 32, 10, 30))  # near, not equal to, the red fridge
    low = _retriever(kb, text_encoder, tau_imd=0.0).retrieve("open the fridge", img, m)
    high = _retriever(kb, text_encoder, tau_imd=1.9).retrieve("open the fridge", img, m)
    assert low.reference.record_id == high.reference.record_id == "sim/Refrigerator/a"
    assert low.needs_refinement and "refine" in low.trace.refinement_note
    assert not high.needs_refinement and "used directly" in high.trace.refinement_note
    assert high.trace.thresholds["tau_imd"] == 1.9


# ----------------------------------------------------------------------------- switches, trace
def test_switches_for_the_ablations(kb: SyntheticKB, text_encoder: Any) -> None:
    img, m = _red_fridge()
    off = _retriever(kb, text_encoder, enabled=False).retrieve("open the fridge", img, m)
    assert off.reference is None and off.trace.priority == 0 and not off.needs_refinement

    no_imd = _retriever(kb, text_encoder, use_imd=False).retrieve("open the fridge", img, m)
    assert "imd" not in no_imd.trace.levels and "visual" in no_imd.trace.levels
    assert no_imd.reference.record_id == "sim/Refrigerator/a" and not no_imd.needs_refinement
    assert "imd" not in no_imd.trace.timings_ms

    no_cos = _retriever(kb, text_encoder, use_cosine=False).retrieve("open the fridge", img, m)
    assert "visual" not in no_cos.trace.levels and no_cos.trace.levels["imd"]["n_in"] == 2

    top1 = _retriever(kb, text_encoder, top_n=1).retrieve("open the fridge", img, m)
    assert top1.trace.levels["imd"]["n_in"] == 1

    no_dense = _retriever(kb, text_encoder, use_dense_fallback=False)
    res = no_dense.retrieve("lift the lid of the kettle", img, m)
    assert res.reference is None and res.trace.priority == 0
    assert "dense" not in res.trace.levels

    no_text = _retriever(kb, text_encoder, use_text=False).retrieve("lift the lid", img, m)
    assert no_text.trace.priority == 0 and no_text.reference.record_id == "sim/Refrigerator/a"
    assert no_text.trace.levels["text"]["n_candidates"] == len(SPECS)


def test_trace_is_json_and_complete(retriever: Retriever) -> None:
    img, m = _red_fridge()
    res = retriever.retrieve("open the door of the fridge", img, m)
    d = json.loads(json.dumps(res.trace.to_dict()))
    assert d["priority"] == 1 and d["reference_id"] == res.reference.record_id
    assert set(d["levels"]) >= {"sparse", "text", "visual", "imd"}
    assert {"tau_den", "tau_imd", "top_n", "imd_top_k"} <= set(d["thresholds"])
    assert all(k in d["timings_ms"] for k in ("sparse", "visual", "imd", "total"))
    assert d["levels"]["imd"]["kept"][0]["record_id"] == d["reference_id"]
    assert d["levels"]["imd"]["kept"][0]["mask"] == "instance mask"
    imds = [k["imd"] for k in d["levels"]["imd"]["kept"]]
    assert imds == sorted(imds)
    assert [r.record_id for r in res.ranked][0] == res.reference.record_id
    assert d["decision"].startswith("priority 1")


def test_query_is_encoded_once_and_only_as_needed(kb: SyntheticKB, text_encoder: Any) -> None:
    calls = {"text": 0}

    class Counting:
        name, dim, device = "count", text_encoder.dim, "cpu"

        def encode(self, texts: Sequence[str]) -> np.ndarray:
            calls["text"] += 1
            return text_encoder.encode(texts)

        def describe(self) -> str:
            return "counting"

    r = Retriever(kb, None, RetrievalConfig(tau_den=0.99), encoders={
        "text": Counting(), "image": ColourImageEncoder(), "dense": ColourDenseEncoder()})
    img, m = _red_fridge()
    r.retrieve("open the fridge", img, m)  # sparse match: no text embedding needed
    assert calls["text"] == 0
    r.retrieve("lift the seat of the toilet", img, m)  # priorities 2 and 3 share one encoding
    assert calls["text"] == 1


def test_encoder_check_is_called(kb: SyntheticKB, text_encoder: Any) -> None:
    sentinel = object()
    Retriever(kb, sentinel, RetrievalConfig(), encoders={
        "text": text_encoder, "image": ColourImageEncoder(), "dense": ColourDenseEncoder()})
    assert kb.checked_with is sentinel


def test_random_kb_scales_and_bench_plot(tmp_path: Any) -> None:
    from robmrag.retrieval.bench import plot_retrieval_scaling

    big = random_kb(400, dense_shape=(8, 6, 6), text_dim=16, image_dim=8, size=48)
    r = Retriever(big, None, RetrievalConfig(use_dense_fallback=False, use_imd=False),
                  encoders={"image": ColourImageEncoder.__new__(ColourImageEncoder)})
    assert len(r.sim_rows) == 360 and len(r.ext_rows) == 40
    p = plot_retrieval_scaling({"scaling": {"sizes": [1000, 5000], "sparse": [0.1, 0.2],
                                            "search_excl_imd": [1.0, 2.0]}},
                               tmp_path / "s.png")
    assert p.is_file()


def test_tau_imd_calibration_replay(retriever: Retriever) -> None:
    from robmrag.retrieval.calibrate import calibrate_tau_imd

    out = calibrate_tau_imd(retriever, quantile=0.5)
    # only the two refrigerators have another instance of their object name
    assert out["n_queries"] == 2
    assert 0.0 < out["tau_imd"] <= 2.0
    assert set(out["percentiles"]) == {"imd_same_instance", "imd_other_instance",
                                       "imd_other_object"}


# ----------------------------------------------------------------------------- ranking levels
class _ArrayInputs:
    def __init__(self, g: np.ndarray, vis: np.ndarray, qc: np.ndarray,
                 cells: list[np.ndarray]) -> None:
        self.g, self.vis, self.qc, self.cells = g, vis, qc, cells

    def query_global(self) -> np.ndarray:
        return self.g

    def candidate_visual(self, rows: np.ndarray) -> np.ndarray:
        return self.vis[rows]

    def query_cells(self) -> np.ndarray:
        return self.qc

    def candidate_cells(self, row: int) -> np.ndarray:
        return self.cells[row]


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def test_ranking_levels_order_keep_and_carry() -> None:
    from robmrag.retrieval.imd import instance_matching_distance
    from robmrag.retrieval.levels import RANKING_LEVELS, active_levels, rank

    assert list(RANKING_LEVELS) == ["visual", "imd"]
    rng = np.random.default_rng(0)
    n = 9
    inp = _ArrayInputs(_unit(rng.normal(size=8)), _unit(rng.normal(size=(n, 8))),
                       _unit(rng.normal(size=(6, 4))),
                       [_unit(rng.normal(size=(5, 4))) for _ in range(n)])
    cfg = RetrievalConfig(top_n=5, imd_top_k=3)
    rows = np.arange(n)[::-1].copy()  # the text level's order
    r = rank(inp, rows, cfg, carry={"text": rows * 10.0})
    cos = inp.vis @ inp.g
    top = rows[np.argsort(-cos[rows], kind="stable")[:5]]
    imd = {int(i): instance_matching_distance(inp.qc, inp.cells[i], cfg.imd_reduce) for i in top}
    want = sorted(top.tolist(), key=lambda i: imd[i])[:3]
    assert r.rows.tolist() == want
    np.testing.assert_allclose(r.scores["imd"], [imd[i] for i in want])
    np.testing.assert_allclose(r.scores["image_cosine"], cos[want], rtol=1e-6)
    assert r.scores["text"].tolist() == [i * 10.0 for i in want]  # carried along
    assert [lv.name for lv in r.levels] == ["visual", "imd"] and r.levels[1].n_in == 5
    assert len(rank(inp, rows, cfg, keep={"imd": None}).rows) == 5
    off = RetrievalConfig(use_cosine=False, use_imd=False)
    assert active_levels(off) == [] and rank(inp, rows, off).rows.tolist() == rows.tolist()


def _anti_imd_level() -> Any:
    """A level that puts the *worst* IMD first: every consumer of the ranking must follow it."""
    from robmrag.retrieval.levels import RankingLevel, _imd_scores

    return RankingLevel("anti_imd", switch="use_imd", score="anti_imd", higher_is_better=True,
                        keep=lambda cfg: None, scores=_imd_scores)


def test_cascade_and_calibration_rank_with_the_registered_levels(
        kb: SyntheticKB, text_encoder: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    from robmrag.retrieval import levels
    from robmrag.retrieval.calibrate import imd_replay

    img, m = _scene((200, 60, 60), (8, 32, 10, 30))
    r = _retriever(kb, text_encoder)
    before = r.retrieve("open the fridge", img, m)
    replay = imd_replay(r)
    monkeypatch.setitem(levels.RANKING_LEVELS, "anti_imd", _anti_imd_level())
    after = r.retrieve("open the fridge", img, m)
    assert [x.record_id for x in after.ranked] == [x.record_id for x in before.ranked][::-1]
    assert after.reference.record_id != before.reference.record_id
    # the replay keeps one candidate per query after the ranking: now the worst, not the best
    worse = imd_replay(r)
    assert (worse.imd_other_object.dropna() >= replay.imd_other_object.dropna()).all()
    assert (worse.imd_other_object.dropna() > replay.imd_other_object.dropna()).any()
