"""Run a method over test episodes: one row per episode, written as it finishes, resumable.

Rows go to ``<out>/rows.jsonl`` behind a header line holding a fingerprint of everything the
results depend on (params sections, the method, the test set, the KB index); a re-run with the
same fingerprint skips the episodes already there, so a killed evaluation resumes and nothing is
lost or duplicated. Episodes run on long-lived workers (one simulator and one method each); a
row depends only on its episode, so results are the same whatever the worker count.

Row fields: ``episode_id, category, split, instance_id, instruction, method, setting``; what the
method did (retrieval priority, reference, refinement, answer, errors; see
:meth:`robmrag.evaluate.method.RobMRAGMethod.predict`); the predicted pose (``pred_row, pred_col,
pred_up, pred_fwd``); ``local_ok`` (the predicted contact lies on the episode's target movable
part where its affordance is >= ``episodes.aff_threshold``: the Local setting's filter); the
outcome (``success@<delta>`` per delta, ``failure``, ``attached``, ``dq``, ``dq_rel``,
``direction_dot``, ``contact_disp``) and ``wall_s``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import time
from pathlib import Path
from typing import Any

import pandas as pd

from robmrag.evaluate.method import MethodSpec
from robmrag.parallel import TaskFailure, WorkerPool, pool_options
from robmrag.runlog import fingerprint as log_fingerprint
from robmrag.runlog import json_default
from robmrag.sim.types import EpisodeSpec

_WORLD: Any = None
_METHOD: Any = None
_P: Any = None


def _init(P: Any, spec: MethodSpec, service: Any = None) -> None:
    global _WORLD, _METHOD, _P
    from robmrag.methods import build_method
    from robmrag.sim.world import SimWorld

    _P = P
    _WORLD = SimWorld(P.scene, gripper_scale=P.rollout.gripper_scale)
    _METHOD = build_method(P, spec, service=service)


def local_ok(world: Any, obs: Any, episode: EpisodeSpec, px: tuple[float, float],
             threshold: float) -> bool:
    """Whether ``px`` lies on the episode's target part where its affordance is >= threshold."""
    from robmrag.sim.affordance import affordance_map

    r, c = int(round(px[0])), int(round(px[1]))
    h, w = obs.link_seg.shape
    if not (0 <= r < h and 0 <= c < w) or episode.target_link not in obs.link_names:
        return False
    if obs.link_seg[r, c] != obs.link_names.index(episode.target_link):
        return False
    aff = affordance_map(obs, [world.part_geometry(li) for li in sorted(world.movable)])
    return bool(aff[r, c] >= threshold)



def _run_episode(task: dict) -> dict:
    from robmrag.assets import load_asset
    from robmrag.sim.rollout import rollout

    P, world, method = _P, _WORLD, _METHOD
    ep = EpisodeSpec.from_dict({k: v for k, v in task["episode"].items() if k != "split"})
    row: dict[str, Any] = {"episode_id": ep.episode_id, "category": ep.category,
                           "split": task["episode"].get("split"), "instance_id": ep.instance_id,
                           "instruction": ep.instruction, "setting": task["setting"]}
    t0 = time.perf_counter()
    info: dict[str, Any] = {}

    def policy(obs: Any) -> Any:
        action, inf = method.predict(obs, ep)
        info.update(inf)
        if action is not None:
            info["local_ok"] = local_ok(world, obs, ep, action.contact_px,
                                        P.episodes.aff_threshold)
        return action

    try:
        asset = load_asset(ep.asset_dir)
        res = rollout(world, asset, ep, policy,
                      dataclasses.replace(P.rollout, render_final=bool(task.get("case"))))
    except Exception as e:  # noqa: BLE001 -- an episode that crashes is a failure row
        row.update(info, failure="crash", error=f"{type(e).__name__}: {e}", local_ok=False,
                   wall_s=time.perf_counter() - t0)
        for d in P.rollout.deltas:
            row[f"success@{d:g}"] = False
        return row
    o = res.outcome
    row.update(info)
    row.setdefault("local_ok", False)
    if res.action is not None:
        a = res.action
        row.update(pred_row=a.contact_px[0], pred_col=a.contact_px[1], pred_up=list(a.up_cam),
                   pred_fwd=list(a.forward_cam))
    for d in P.rollout.deltas:
        row[f"success@{d:g}"] = bool(o.success.get(f"{d:g}", False))
    row.update(o.row_fields(), contact_link=o.contact_link, contact_disp=o.contact_disp,
               wall_s=time.perf_counter() - t0)
    if task.get("case") and res.observation is not None:
        from robmrag.evaluate.cases import save_case

        row["case"] = str(save_case(Path(task["case"]), row, res.observation, res.final_rgb,
                                    getattr(method, "last_views", None)))
    return row


def _lost_episode(deltas: tuple[float, ...], task: dict, f: TaskFailure) -> dict:
    """The row of an episode whose worker kept dying (``crashed``) or hanging (``timeout``): a
    failed episode, counted in every denominator."""
    e = task["episode"]
    row: dict[str, Any] = {"episode_id": e["episode_id"], "category": e["category"],
                           "split": e.get("split"), "instance_id": e["instance_id"],
                           "instruction": e.get("instruction", ""), "setting": task["setting"],
                           "failure": f.kind, "error": f"{f.detail} ({f.attempts} attempts)",
                           "local_ok": False, "attached": False, "dq": 0.0}
    for d in deltas:
        row[f"success@{d:g}"] = False
    return row


#: The package parts an evaluation row is computed by (as the evaluate stage's DVC deps).
EVALUATION_CODE = ("evaluate", "methods", "retrieval", "refine", "generate", "encoders", "sim",
                   "kb", "assets", "serve", "parallel.py", "config.py")


def fingerprint(P: Any, spec: MethodSpec, episodes: list[dict], extra: str = "") -> str:
    """Hash of what an evaluation's rows depend on: the method, the settings, the episodes, the
    KB index and the source of the code that computes a row (:data:`EVALUATION_CODE`)."""
    from robmrag.config import kb_dir

    kb_index = kb_dir(P) / "index.parquet"
    return log_fingerprint({
        "spec": dataclasses.asdict(spec),
        "sections": {s: dataclasses.asdict(getattr(P, s)) for s in
                     ("scene", "camera", "episodes", "rollout", "retrieval", "refine", "encoders")},
        "episodes": [e["episode_id"] for e in episodes],
        "kb": hashlib.sha256(kb_index.read_bytes()).hexdigest() if kb_index.exists() else None,
        "extra": extra,
    }, EVALUATION_CODE)


def _read_rows(path: Path, fp: str) -> dict[str, dict]:
    from robmrag.runlog import read_log

    return read_log(path, fp, key=lambda r: r["episode_id"])  # type: ignore[return-value]


def evaluate(P: Any, spec: MethodSpec, episodes: list[dict], out_dir: str | Path,
             setting: str, workers: int | None = None, extra_fingerprint: str = "",
             cases: set[str] | None = None) -> pd.DataFrame:
    """Evaluate ``spec`` on ``episodes`` (dicts as in ``data/testset/episodes.jsonl``).

    ``cases``: episode ids whose pictures are kept for the report's gallery
    (``<out_dir>/cases/<episode_id>.npz``, :mod:`robmrag.evaluate.cases`).

    Returns:
        One row per episode, in the order of ``episodes``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "rows.jsonl"
    fp = fingerprint(P, spec, episodes, extra_fingerprint)
    done = _read_rows(path, fp)
    if done:
        print(f"evaluate[{setting}/{spec.name}]: resuming, {len(done)}/{len(episodes)} "
              f"episodes already in {path}")
        # rewrite without cut lines so the file stays clean
        path.write_text(json.dumps({"fingerprint": fp}) + "\n"
                        + "".join(json.dumps(r, default=json_default) + "\n"
                                  for r in done.values()))
    else:
        path.write_text(json.dumps({"fingerprint": fp}) + "\n")
    cases = cases or set()
    todo = [{"episode": e, "setting": setting,
             "case": str(out / "cases" / f"{e['episode_id']}.npz")
             if e["episode_id"] in cases else None}
            for e in episodes if e["episode_id"] not in done]
    key = f"success@{min(P.rollout.deltas):g}"
    if todo:
        from robmrag.serve.method import method_service

        n_workers = min(workers or P.base.workers, len(todo))
        lost = functools.partial(_lost_episode, tuple(P.rollout.deltas))
        with method_service(P, spec, n_workers, out / "service.json") as service, \
                path.open("a") as f, \
                WorkerPool(_run_episode, n_workers, _init, (P, spec, service), on_failure=lost,
                           **pool_options(P.base)) as pool:
            for _, row in pool.imap(
                todo, label=f"evaluate {setting}/{spec.name}", unit="episode",
                summarize=lambda rs: f"{key} {sum(r[key] for r in rs)}/{len(rs)}",
            ):
                f.write(json.dumps(row, default=json_default) + "\n")
                f.flush()
                done[row["episode_id"]] = row
    return pd.DataFrame([done[e["episode_id"]] for e in episodes])


def load_episodes(folder: str | Path = "data/testset", split: str | None = None) -> list[dict]:
    """The frozen test episodes of the test-set ``folder`` (:func:`robmrag.config.testset_dir`)
    as dicts (``split`` filters seen/unseen)."""
    path = Path(folder) / "episodes.jsonl"
    eps = [json.loads(line) for line in path.read_text().splitlines()]
    return [e for e in eps if split is None or e.get("split") == split]
