"""Retrieval timings per level and against KB size (``robmrag bench retrieval``).

Median milliseconds per query for each level, at the small KB and at a synthetic 20,000-record
KB, and retrieval time against KB size.

Query encoding (text, global image, dense map) happens once per query and is timed separately
(``encode_*``); the level timings (``sparse``, ``dense``, ``cross_source``, ``visual``, ``imd``)
are the search over the stored KB features, measured with pre-encoded queries so that every KB
size sees the same queries. ``search_excl_imd`` is the sum of the text and visual levels of a
query (target: <= 20 ms at 20,000 records on CPU); ``imd`` covers the top-n candidates
(target: <= 200 ms for top-5).

Synthetic KBs (:func:`robmrag.retrieval.synthetic.random_kb`) have random unit features of the
real shapes; their text features are random, so a query that BM25 does not match always falls
through to priority 3 and both dense levels are timed. Half the queries name a simulation-source
object (priority 1), half an unseen one.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from robmrag.plotting import save_figure
from robmrag.retrieval.cascade import Query, Retriever
from robmrag.retrieval.config import RetrievalConfig
from robmrag.retrieval.synthetic import disc_mask, random_kb

LEVELS = ("sparse", "dense", "cross_source", "visual", "imd")
ENCODE = ("encode_text", "encode_image", "encode_dense")


def bench_queries(n: int = 12, seed: int = 0, size: int = 336) -> list[tuple[str, np.ndarray,
                                                                              np.ndarray]]:
    """``n`` synthetic queries (instruction, rgb, mask): half seen objects, half unseen ones."""
    from robmrag.assets import all_categories
    from robmrag.assets.instructions import make_instruction

    rng = np.random.default_rng(seed)
    seen = [c for c in all_categories() if c.split == "seen"]
    unseen = [c for c in all_categories() if c.split == "unseen"]
    out = []
    for i in range(n):
        cat = (seen if i % 2 == 0 else unseen)[int(rng.integers(10))]
        text = make_instruction(cat.name, cat.parts[0], rng)
        center = (int(rng.integers(120, 216)), int(rng.integers(120, 216)))
        m = disc_mask(size, center, int(rng.integers(40, 90)))
        img = rng.integers(150, 255, (size, size, 3)).astype(np.uint8)
        img[m] = rng.integers(0, 120, 3).astype(np.uint8)
        out.append((text, img, m))
    return out


def _median(values: list[float]) -> float | None:
    return round(statistics.median(values), 3) if values else None


def time_retriever(retriever: Retriever, queries: list[Query], repeats: int = 2,
                   cold: bool = True) -> dict[str, Any]:
    """Median ms per query of each level over ``queries`` (pre-encoded) x ``repeats``.

    Args:
        retriever: The retriever.
        queries: Encoded queries.
        repeats: Passes.
        cold: Clear the reference-cell cache before each query, so that IMD includes reading
            the candidates' masks and dense maps.

    Returns:
        ``{level: median ms}`` for the levels that ran, ``search_excl_imd`` (per-query sum of the
        text and visual levels), ``total_excl_encoding`` and ``n_runs`` per level; the
        priorities seen.
    """
    per: dict[str, list[float]] = {k: [] for k in (*LEVELS, "search_excl_imd",
                                                   "total_excl_encoding")}
    prios: dict[int, int] = {}
    for _ in range(repeats):
        for q in queries:
            if cold:
                retriever.clear_cache()
            res = retriever.retrieve(q.instruction, q.rgb, q.mask, query=q)
            t = res.trace.timings_ms
            for k in LEVELS:
                if k in t:
                    per[k].append(t[k])
            per["search_excl_imd"].append(sum(t.get(k, 0.0) for k in LEVELS if k != "imd"))
            per["total_excl_encoding"].append(t["total"] - sum(t.get(k, 0.0) for k in ENCODE))
            prios[res.trace.priority] = prios.get(res.trace.priority, 0) + 1
    out: dict[str, Any] = {k: _median(v) for k, v in per.items() if v}
    out["n_runs"] = {k: len(v) for k, v in per.items() if v}
    out["priorities"] = {str(k): v for k, v in sorted(prios.items())}
    return out


def _encoders(params: Any) -> dict[str, Any]:
    from robmrag.encoders import build_from_config

    d = params.encoders.as_dict()
    return {k: build_from_config(k, d[k]) for k in ("text", "image", "dense")}  # type: ignore[arg-type]


def bench_retrieval(params: Any, sizes: tuple[int, ...] = (1000, 5000, 20000),
                    n_queries: int = 12, repeats: int = 2,
                    kb_dir: str | Path | None = None) -> dict[str, Any]:
    """The whole retrieval benchmark (see the module docstring).

    Args:
        params: :class:`robmrag.config.Params` (``encoders`` and ``retrieval`` are used).
        sizes: Synthetic KB sizes of the scaling curve (20,000 is the headline).
        n_queries: Queries per KB.
        repeats: Passes over the queries.
        kb_dir: The small KB (default ``<data_dir>/kb``); a synthetic KB of 300 records stands in
            when it has not been built.

    Returns:
        One JSON-ready dict: ``small_kb`` and ``synthetic`` (per size) level timings, ``targets``
        and whether they are met, the query encoding medians and the backends.
    """
    import robmrag.kb

    cfg: RetrievalConfig = params.retrieval
    encs = _encoders(params)
    raw = bench_queries(n_queries, params.base.seed)
    out: dict[str, Any] = {"retrieval": {"top_n": cfg.top_n, "imd_reduce": cfg.imd_reduce,
                                         "tau_den": cfg.tau_den, "tau_imd": cfg.tau_imd},
                           "encoders": {k: e.describe() for k, e in encs.items()}}
    from robmrag.config import kb_dir as params_kb_dir

    kb_path = Path(kb_dir) if kb_dir is not None else params_kb_dir(params)
    small: Any
    try:
        small = robmrag.kb.load(kb_path)
        _ = small.features_info
        small_name = f"{kb_path} ({len(small)} records)"
    except (FileNotFoundError, OSError, ValueError) as e:
        small = random_kb(300, seed=params.base.seed)
        small_name = f"synthetic 300 records (no built KB at {kb_path}: {type(e).__name__})"
    r_small = Retriever(small, params.encoders if hasattr(small, "root") else None, cfg,
                        encoders=encs)
    queries = [r_small.query(t, img, m).encode_all() for t, img, m in raw]
    enc_t = {k: _median([q.timings_ms[k] for q in queries if k in q.timings_ms]) for k in ENCODE}
    out["query_encoding_ms"] = enc_t
    out["small_kb"] = {"kb": small_name, "build_s": r_small.build_timings_s,
                       **time_retriever(r_small, queries, repeats)}
    synth: dict[str, Any] = {}
    for n in sizes:
        t0 = time.perf_counter()
        kb = random_kb(n, seed=params.base.seed)
        t_kb = time.perf_counter() - t0
        r = Retriever(kb, None, cfg, encoders=encs)
        synth[str(n)] = {"make_kb_s": round(t_kb, 2), "build_s": r.build_timings_s,
                         **time_retriever(r, queries, repeats)}
        del r, kb
    out["synthetic"] = synth
    big = synth.get("20000")
    if big is not None:
        out["targets"] = {
            "search_excl_imd_ms_at_20000": big.get("search_excl_imd"),
            "search_excl_imd_target_ms": 20.0,
            "search_excl_imd_met": (big.get("search_excl_imd") or 1e9) <= 20.0,
            "imd_top5_ms_at_20000": big.get("imd"),
            "imd_target_ms": 200.0,
            "imd_met": (big.get("imd") or 1e9) <= 200.0,
        }
    out["scaling"] = {"sizes": [int(s) for s in sizes],
                      **{k: [synth[str(s)].get(k) for s in sizes]
                         for k in (*LEVELS, "search_excl_imd", "total_excl_encoding")}}
    return out


def plot_retrieval_scaling(results: dict[str, Any], path: str | Path) -> Path:
    """Median ms per level against KB size (log-log), from :func:`bench_retrieval`'s dict.

    Args:
        results: The benchmark dict (its ``scaling`` entry is used).
        path: Output PNG.

    Returns:
        The written path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sc = results["scaling"]
    sizes = sc["sizes"]
    fig, ax = plt.subplots(figsize=(6.0, 3.4), dpi=130)
    for k in (*LEVELS, "search_excl_imd"):
        ys = sc.get(k)
        if ys and any(y is not None for y in ys):
            pts = [(s, y) for s, y in zip(sizes, ys, strict=True) if y is not None]
            ax.plot(*zip(*pts, strict=True), marker="o", lw=2 if k == "search_excl_imd" else 1,
                    label=k)
    ax.axhline(20.0, color="grey", ls="--", lw=0.8)
    ax.text(float(np.sqrt(sizes[0] * sizes[-1])), 18.5, "20 ms target (excl. IMD)", fontsize=7,
            color="grey", ha="center", va="top")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(sizes, [f"{s // 1000}k" if s % 1000 == 0 else str(s) for s in sizes])
    ax.minorticks_off()
    ax.set_xlabel("KB records (synthetic)")
    ax.set_ylabel("median ms per query")
    host = results.get("host")
    where = f"{host['cpus']} CPUs, {host['machine']}" if host else "CPU"
    ax.set_title(f"Retrieval time vs KB size ({where})", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return save_figure(fig, path)
