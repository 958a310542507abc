"""Calibration of ``tau_imd`` (the IMD threshold of the refinement decision) on a KB.

The paper's tau_IMD is "empirically determined" and the released value (135) is in VGG19 units
that do not transfer. Here it is calibrated by a **leave-one-instance-out** replay of the cascade's
geometric level on the KB's own simulation records, using only stored features (nothing is
re-encoded):

- each simulation record ``q`` plays a seen-split query: its stored dense map inside its instance
  mask is the observation, its stored ``image_obs`` feature the global feature;
- its candidates are the records of the same object name (what a priority-1 match gives) of
  *other instances* (the test set holds other instances of the seen categories), reduced to the
  visual top-n by ``image_obs(q) . image_ctc`` (the query's ``visual_field``) and ordered by
  IMD: the cascade's own ranking levels (:mod:`robmrag.retrieval.levels`);
- the minimum IMD over them is what the cascade would compare with tau_imd.

``tau_imd`` is the ``quantile`` (default 0.5) of these minima: a reference at least as close as
the typical held-out-instance match is used directly, the farther half goes to refinement. The
report also gives, for context, the same statistic against *the same instance* in other episodes
(viewpoint and joint state differ, geometry equal: the floor) and against *other object names*
(the ceiling), and the mean camera-view angle between query and chosen reference below and above
the threshold.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from robmrag.retrieval.levels import rank


class _ReplayInputs:
    """:class:`~robmrag.retrieval.levels.LevelInputs` of a KB record replayed as the query."""

    def __init__(self, retriever: Any, q_feats: np.ndarray, c_feats: np.ndarray, qi: int) -> None:
        self.r, self.q_feats, self.c_feats, self.qi = retriever, q_feats, c_feats, qi

    def query_global(self) -> np.ndarray:
        return self.q_feats[self.qi]

    def candidate_visual(self, rows: np.ndarray) -> np.ndarray:
        return self.c_feats[rows]

    def query_cells(self) -> np.ndarray:
        return self.r.reference_cells(self.qi)[0]

    def candidate_cells(self, row: int) -> np.ndarray:
        return self.r.reference_cells(row)[0]


def _view_dir(rec: Any) -> np.ndarray | None:
    ep = getattr(rec, "episode", None)
    if ep is None:
        return None
    c = ep.camera
    return np.array([math.cos(c.phi) * math.cos(c.theta), math.cos(c.phi) * math.sin(c.theta),
                     math.sin(c.phi)])


def _angle(a: Any, b: Any) -> float:
    va, vb = _view_dir(a), _view_dir(b)
    if va is None or vb is None:
        return float("nan")
    return float(math.degrees(math.acos(float(np.clip(va @ vb, -1.0, 1.0)))))


def imd_replay(retriever: Any, max_queries: int | None = None, seed: int = 0) -> pd.DataFrame:
    """The leave-one-instance-out replay (module docstring), one row per query record.

    Args:
        retriever: A :class:`~robmrag.retrieval.Retriever` with the IMD level on.
        max_queries: Subsample the query records (``None``: all simulation records).
        seed: Seed of the subsample.

    Returns:
        Columns ``record_id``, ``object_name``, ``imd_other_instance`` (the calibration
        statistic), ``imd_same_instance``, ``imd_other_object``, ``ref_id`` and ``view_angle_deg``
        (between the query's and its reference's cameras).
    """
    r = retriever
    cfg = r.cfg
    recs = r.records
    sim = [int(i) for i in r.sim_rows]
    if max_queries is not None and len(sim) > max_queries:
        sim = sorted(np.random.default_rng(seed).choice(sim, max_queries, replace=False).tolist())
    inst = {int(i): (r.groups[i], recs[i].instance_id) for i in r.sim_rows}
    q_feats = np.asarray(r.kb.features("image_obs"), np.float32)
    c_feats = r.image_feats if r.image_feats is not None else np.asarray(
        r.kb.features("image_ctc"), np.float32)
    rows = []
    for qi in sim:
        g, iid = inst[qi]

        def best(cands: list[int], qi: int = qi) -> tuple[float, int | None]:
            if not cands:
                return float("nan"), None
            ranking = rank(_ReplayInputs(r, q_feats, c_feats, qi), cands, cfg,
                           keep={"imd": None})
            if "imd" not in ranking.scores:
                raise ValueError("imd_replay needs the IMD level on (retrieval.use_imd)")
            return float(ranking.scores["imd"][0]), int(ranking.rows[0])

        others = [j for j in r.sim_group_rows[g] if inst[j][1] != iid]
        same = [j for j in r.sim_group_rows[g] if inst[j][1] == iid and j != qi]
        rng = np.random.default_rng(qi)
        pool = [j for j in sim if inst[j][0] != g]
        other_obj = [int(j) for j in rng.choice(pool, min(len(pool), 50), replace=False)] \
            if pool else []
        d_other, ref = best(others)
        rows.append({
            "record_id": recs[qi].record_id, "object_name": g,
            "imd_other_instance": d_other, "imd_same_instance": best(same)[0],
            "imd_other_object": best(other_obj)[0],
            "ref_id": None if ref is None else recs[ref].record_id,
            "view_angle_deg": float("nan") if ref is None else _angle(recs[qi], recs[ref]),
        })
    return pd.DataFrame(rows)


def calibrate_tau_imd(retriever: Any, quantile: float = 0.5, max_queries: int | None = None,
                      seed: int = 0) -> dict[str, Any]:
    """Choose ``tau_imd`` as the ``quantile`` of the held-out-instance minimum IMD.

    Args:
        retriever: A :class:`~robmrag.retrieval.Retriever` (IMD level on).
        quantile: Share of seen-split-like queries whose reference is used directly.
        max_queries: Subsample of query records.
        seed: Seed of the subsample.

    Returns:
        ``tau_imd`` (rounded to 3 decimals), the quantile, the number of queries, percentiles
        (10/25/50/75/90) of the three distributions, the share of queries below tau for each,
        and the mean view angle below / above tau.
    """
    df = imd_replay(retriever, max_queries, seed)
    d = df.imd_other_instance.dropna()
    if d.empty:
        raise ValueError("no simulation record has another instance of its object name: "
                         "tau_imd cannot be calibrated on this KB")
    tau = float(np.quantile(d, quantile))

    def pct(col: str) -> dict[str, float]:
        v = df[col].dropna()
        return {f"p{q}": round(float(np.percentile(v, q)), 4) for q in (10, 25, 50, 75, 90)} \
            if len(v) else {}

    below = df.imd_other_instance < tau
    return {
        "tau_imd": round(tau, 3), "quantile": quantile, "n_queries": int(len(d)),
        "imd_reduce": retriever.cfg.imd_reduce, "top_n": retriever.cfg.top_n,
        "percentiles": {c: pct(c) for c in ("imd_same_instance", "imd_other_instance",
                                             "imd_other_object")},
        "share_below_tau": {c: round(float((df[c].dropna() < tau).mean()), 3)
                            for c in ("imd_same_instance", "imd_other_instance",
                                      "imd_other_object")},
        "view_angle_deg_below": round(float(df.view_angle_deg[below].mean()), 2),
        "view_angle_deg_above": round(float(df.view_angle_deg[~below].mean()), 2),
    }
