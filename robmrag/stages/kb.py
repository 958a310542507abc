"""The ``kb`` stage: the multi-source manipulation knowledge base, ``data/kb``.

Groups of trials, one group per (source, category):

- ``sim``: train instances of each seen category (``kb.sim_categories``); trial ``t`` uses
  instance ``t mod n`` with its own seed; a trial is kept when the oracle pull passes the
  released acceptance test (:mod:`robmrag.kb.sim_source`);
- ``robotic-standin`` / ``internet-standin``: new ``ext-`` instances generated into the KB
  folder, 2D-only records in another style (:mod:`robmrag.kb.external`; STAND-INS of real data).

The first ``want`` accepted trials (by trial index) of a group are its records. Trials run in
rounds on long-lived workers (one renderer each) and every trial is appended to
``trials.jsonl`` as it finishes (with a fingerprint of everything a trial depends on), so the KB
is the same whatever the worker count and a killed run resumes. Real external cases
(``kb.external_dir``) are imported after. Then ``index.parquet`` is validated and written, the
encoder features are computed (unless up to date), the leakage check runs (a test instance in
the KB fails the stage), so does the twin check by shape parameters
(:func:`robmrag.kb.split_report.assert_no_twins`), and ``reports/metrics/kb.json`` and the KB
browser figure are written. The split report with the retrieval's IMD is the ``split`` stage's
(:mod:`robmrag.stages.split`), so that the retrieval's settings never re-run the KB.
"""

from __future__ import annotations

import dataclasses
import json
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from robmrag.assets import get_category, load_library
from robmrag.config import Params
from robmrag.kb.sim_source import KBTrial
from robmrag.parallel import TaskFailure, pool_options, run_tasks
from robmrag.runlog import json_default

FIGURE_PATH = Path("figures/kb_browser.png")
METRICS_PATH = Path("metrics/kb.json")
LOG_FILE = "trials.jsonl"
_SOURCE_TAG = {"sim": 30, "robotic-standin": 31, "internet-standin": 32}


@dataclass
class KBResult:
    """What the stage produced.

    Attributes:
        kb: The knowledge base (``robmrag.kb.load(data/kb)``).
        summary: Per (source, category): records, trials, acceptance rate.
        metrics: The content of ``reports/metrics/kb.json``.
        figure_path: The KB browser figure.
    """

    kb: Any
    summary: pd.DataFrame
    metrics: dict
    figure_path: Path | None


def kb_dir(P: Params) -> Path:
    """Where the KB lives (:func:`robmrag.config.kb_dir`)."""
    from robmrag.config import kb_dir as _kb_dir

    return _kb_dir(P)


#: The package parts a KB trial is computed by (as the kb stage's DVC deps).
TRIAL_CODE = ("sim", "assets", "kb", "stages/kb.py", "stages/testset.py", "parallel.py",
              "config.py")


def fingerprint(P: Params, groups: dict[str, list[tuple]]) -> str:
    """A hash of everything a trial's result depends on (for safe resumption): the seed, the
    simulation sections, the stored-file settings and every group's instances (ids, folders,
    content hashes), and the source of the code that runs a trial (:data:`TRIAL_CODE`). Test
    instances are not in it: they never enter a trial."""
    from robmrag.runlog import fingerprint as log_fingerprint

    return log_fingerprint({
        "seed": P.base.seed,
        "sections": {s: dataclasses.asdict(getattr(P, s))
                     for s in ("scene", "camera", "episodes", "rollout")},
        "kb": {k: getattr(P.kb, k) for k in ("depth_dtype", "standin_min_arrow_ratio")},
        "groups": {k: [list(x) for x in v] for k, v in sorted(groups.items())},
    }, TRIAL_CODE)


# ----------------------------------------------------------------------------- worker side
_WORLD: Any = None
_P: Params | None = None


def _init(P: Params) -> None:
    global _WORLD, _P
    from robmrag.kb.sim_source import KBWorld

    if (_WORLD is not None and _WORLD.cfg == P.scene
            and _WORLD.gripper_scale == P.rollout.gripper_scale):
        _P = P  # keep this process's renderer (its start-up costs seconds)
        return
    _P = P
    _WORLD = KBWorld(P.scene, gripper_scale=P.rollout.gripper_scale)


def _run_trial(t: KBTrial) -> dict:
    assert _P is not None and _WORLD is not None
    t0 = time.perf_counter()
    try:
        if t.source == "sim":
            from robmrag.kb.sim_source import run_sim_trial

            row = run_sim_trial(_WORLD, _P, t)
        else:
            from robmrag.kb.external import run_standin_trial

            row = run_standin_trial(_WORLD, _P, t)
    except Exception as e:  # noqa: BLE001 -- every trial must give a row
        _WORLD.light_style = None
        row = {"source": t.source, "category": t.category, "trial": t.trial,
               "instance_id": t.instance_id, "accepted": False, "failure": "crash",
               "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(limit=6)}
    row["trial_s"] = round(time.perf_counter() - t0, 4)
    return row


def _lost_trial(t: KBTrial, f: TaskFailure) -> dict:
    """The log row of a trial whose worker kept dying or hanging (retried on a resume, like a
    ``crash``)."""
    return {"source": t.source, "category": t.category, "trial": t.trial,
            "instance_id": t.instance_id, "accepted": False, "failure": f.kind,
            "error": f"{f.detail} ({f.attempts} attempts)"}


# ----------------------------------------------------------------------------- driver side
def _group(source: str, category: str) -> str:
    return f"{source}|{category}"


def _files_present(row: dict, kb: Path) -> bool:
    from robmrag.kb.schema import IMAGE_COLUMNS

    rec = row.get("record") or {}
    return all((kb / rec[c]).is_file() for c in IMAGE_COLUMNS.values() if rec.get(c))


def selected(done: dict[tuple[str, int], dict], groups: dict, want: dict) -> dict[str, list[dict]]:
    """Per group, the first ``want`` accepted trials by trial index (the group's records)."""
    out = {}
    for key in groups:
        mine = [done[k] for k in sorted(k for k in done if k[0] == key)]
        out[key] = [r for r in mine if r["accepted"]][: want[key]]
    return out


def _load_log(path: Path, fp: str) -> dict[tuple[str, int], dict]:
    from robmrag.runlog import read_log

    # crashes are retried (a fixed bug must not stay in the log)
    return read_log(path, fp, key=lambda r: (_group(r["source"], r["category"]), r["trial"]),
                    keep=lambda r: r.get("failure") not in ("crash", "crashed", "timeout")
                    )  # type: ignore[return-value]



def plan_groups(P: Params, out: Path) -> tuple[pd.DataFrame, Path, dict, dict, dict]:
    """The trial groups of the KB (stand-in instances are generated into ``out`` here).

    Returns:
        ``(library index, library folder, library content hashes, groups, wanted)``:
        ``groups[key] = [(instance_id, asset_dir, content hash), ...]`` and ``wanted[key]`` the
        records wanted, with ``key = "<source>|<Category>"``.
    """
    from robmrag.kb.external import generate_standin_assets
    from robmrag.kb.leakage import asset_content_hash, library_hashes
    from robmrag.kb.sim_source import rel_to

    lib_root = Path(P.base.data_dir) / "assets"
    index = load_library(lib_root)
    project = Path.cwd()
    lib_hash = library_hashes(index, lib_root)
    groups: dict[str, list[tuple[str, str, str]]] = {}
    want: dict[str, int] = {}
    train = index[index.split == "train"]
    for c in P.kb.seen_sim_categories():
        rows = train[train.category == c].sort_values("instance_id")
        if not len(rows):
            print(f"kb: WARNING: no train instances of {c}; it has no simulation records")
            continue
        groups[_group("sim", c)] = [
            (str(r.instance_id), rel_to(lib_root / r.path, project),
             lib_hash[f"{c}/{r.instance_id}"]) for r in rows.itertuples()]
        want[_group("sim", c)] = P.kb.sim_records_per_category
    if P.kb.standin_records_per_category > 0:
        from robmrag.assets.library import standin_families

        for src, cats in (("robotic-standin", P.kb.robotic_standin_categories),
                          ("internet-standin", P.kb.internet_standin_categories)):
            for c in cats:
                fams = standin_families(index, c) if P.assets.source == "procedural" else None
                if fams is not None and not fams:
                    print(f"kb: no {src} stand-ins of {c}: every family of its generator is used "
                          "by a test instance (its queries go cross-category)")
                    continue
                infos = generate_standin_assets(out, src, c, P.kb.standin_instances_per_category,
                                                P.base.seed, fams)
                groups[_group(src, c)] = [(a.instance_id, rel_to(a.root, project),
                                           asset_content_hash(a.root)) for a in infos]
                want[_group(src, c)] = P.kb.standin_records_per_category
    return index, lib_root, lib_hash, groups, want


def run_kb(P: Params) -> KBResult:
    """Build ``data/kb``; write ``reports/metrics/kb.json`` and the KB browser figure.

    Raises:
        robmrag.kb.leakage.LeakageError: A test instance (by key or content) is in the KB.
    """
    from robmrag.stages.testset import plan_round

    out = kb_dir(P)
    out.mkdir(parents=True, exist_ok=True)
    project = Path.cwd()
    index, lib_root, lib_hash, groups, want = plan_groups(P, out)
    fp = fingerprint(P, groups)
    log_path = out / LOG_FILE
    done = _load_log(log_path, fp)
    if done:
        print(f"kb: resuming, {len(done)} trials already in {log_path}")
    else:
        log_path.write_text(json.dumps({"fingerprint": fp}) + "\n")

    def make(key: str, t: int) -> KBTrial:
        source, c = key.split("|")
        iid, adir, h = groups[key][t % len(groups[key])]
        return KBTrial(source, c, t, adir, iid, h,
                       (P.base.seed, _SOURCE_TAG[source], get_category(c).index, t),
                       str(out), str(project))

    keys = list(groups)
    t_start = time.perf_counter()
    n_run, n_acc_run = 0, 0
    with log_path.open("a") as log:
        while True:
            todo = []
            for w in sorted(set(want.values())):
                ks = [k for k in keys if want[k] == w]
                todo += plan_round(done, ks, w, w * P.kb.max_candidates_per_record)
            if not todo:
                break
            tasks = [make(k, t) for k, t in todo]
            for _, row in run_tasks(
                _run_trial, tasks, workers=P.base.workers, initializer=_init, initargs=(P,),
                on_failure=_lost_trial, **pool_options(P.base),
                label=f"kb trials (round of {len(tasks)})", unit="trial",
                summarize=lambda rs: f"accepted {sum(r['accepted'] for r in rs)}/{len(rs)}",
            ):
                log.write(json.dumps(row, default=json_default) + "\n")
                log.flush()
                done[(_group(row["source"], row["category"]), row["trial"])] = row
                n_run += 1
                n_acc_run += bool(row["accepted"])
        # selected records whose files went missing (deleted by hand) are simply redone
        redo = [(_group(r["source"], r["category"]), r["trial"])
                for rows in selected(done, groups, want).values() for r in rows
                if not _files_present(r, out)]
        if redo:
            print(f"kb: {len(redo)} records have missing files; redoing their trials")
            for _, row in run_tasks(_run_trial, [make(k, t) for k, t in redo],
                                    workers=P.base.workers, initializer=_init, initargs=(P,),
                                    on_failure=_lost_trial, **pool_options(P.base),
                                    label="kb trials (redo)", unit="trial"):
                log.write(json.dumps(row, default=json_default) + "\n")
                log.flush()
                done[(_group(row["source"], row["category"]), row["trial"])] = row
                n_run += 1
                n_acc_run += bool(row["accepted"])
    build_wall = time.perf_counter() - t_start
    return _finish(P, out, index, lib_root, lib_hash, groups, want, done,
                   {"wall_s": build_wall, "trials_run": n_run, "accepted_run": n_acc_run})


def _finish(P: Params, out: Path, index: pd.DataFrame, lib_root: Path, lib_hash: dict,
            groups: dict, want: dict, done: dict, build: dict) -> KBResult:
    from robmrag.kb import load, write_index
    from robmrag.kb.browser import render_kb_browser
    from robmrag.kb.external import import_external_cases
    from robmrag.kb.features import compute_features, up_to_date
    from robmrag.kb.leakage import LeakageError, check_leakage

    rows, summary = [], []
    chosen = selected(done, groups, want)
    for key in groups:
        source, c = key.split("|")
        mine = [done[k] for k in sorted(k for k in done if k[0] == key)]
        acc = chosen[key]
        rows += [r["record"] for r in acc]
        fails = pd.Series([r.get("failure") or "rejected" for r in mine if not r["accepted"]])
        summary.append({
            "source": source, "category": c, "split": get_category(c).split,
            "records": len(acc), "wanted": want[key], "trials": len(mine),
            "accepted_trials": sum(r["accepted"] for r in mine),
            "acceptance_rate": round(sum(r["accepted"] for r in mine) / max(len(mine), 1), 4),
            "top_rejection": fails.value_counts().index[0] if len(fails) else "",
        })
        if len(acc) < want[key]:
            print(f"kb: WARNING: {key}: {len(acc)} of {want[key]} records after {len(mine)} "
                  f"trials (top rejection: {summary[-1]['top_rejection']})")
        crashes = [r for r in mine if r.get("failure") == "crash"]
        if crashes:
            print(f"kb: WARNING: {key}: {len(crashes)} crashed trials, first: "
                  f"{crashes[0].get('error')}")
    n_external = 0
    if P.kb.external_dir:
        ext = import_external_cases(P.kb.external_dir, out, P.kb.external_source)
        n_external = len(ext)
        rows += ext
        for src in sorted({r["source"] for r in ext}):
            for c in sorted({r["category"] for r in ext if r["source"] == src}):
                n = sum(1 for r in ext if r["source"] == src and r["category"] == c)
                summary.append({"source": src, "category": c or "(none)",
                                "split": get_category(c).split if c and _known(c) else "",
                                "records": n, "wanted": n, "trials": 0, "accepted_trials": 0,
                                "acceptance_rate": float("nan"), "top_rejection": ""})
    write_index(rows, out)
    _sweep(out, rows)
    kb = load(out)
    t0 = time.perf_counter()
    if up_to_date(out, list(kb.df.record_id), P.encoders, P.kb):
        print("kb: features up to date")
        feat = json.loads((out / "features.json").read_text())
    else:
        feat = compute_features(kb, P.encoders, P.kb)
    feat_s = time.perf_counter() - t0
    leak = check_leakage(kb, index, lib_root, ".", hashes=lib_hash)
    summ = pd.DataFrame(summary)
    metrics = _metrics(P, kb, summ, done, build, feat, feat_s, leak, n_external)
    out_file = P.base.reports / METRICS_PATH
    out_file.parent.mkdir(parents=True, exist_ok=True)
    out_file.write_text(json.dumps(metrics, indent=2, sort_keys=True, default=json_default)
                            + "\n")
    if not leak.ok:
        lines = "\n  ".join(leak.offenders[:20])
        raise LeakageError(f"kb: LEAKAGE: {len(leak.offenders)} problem(s); the KB must hold no "
                           f"test instance:\n  {lines}")
    print(f"kb: leakage check passed ({leak.n_records} records, {leak.n_hashed} asset contents "
          f"compared with {leak.n_test_instances} test instances)")
    from robmrag.kb.split_report import assert_no_twins, split_report

    # by shape parameters only (the split stage adds the retrieval's IMD to its report)
    assert_no_twins(split_report(index, lib_root, kb.df, P.kb.twin_threshold, None))
    print(f"kb: twin check passed (no test instance has a KB instance closer than "
          f"{P.kb.twin_threshold} by shape parameters; the split stage writes the report)")
    fig = render_kb_browser(kb, P.base.reports / FIGURE_PATH, P.kb.browser_per_source)
    return KBResult(kb=kb, summary=summ.set_index(["source", "category"]), metrics=metrics,
                    figure_path=fig)


def _known(c: str) -> bool:
    from robmrag.assets import category_names

    return c in category_names()


def _sweep(out: Path, rows: list[dict]) -> None:
    """Remove image files no record refers to (accepted trials beyond a group's want)."""
    from robmrag.kb.schema import IMAGE_COLUMNS

    keep = {(out / r[c]).resolve() for r in rows for c in IMAGE_COLUMNS.values() if r.get(c)}
    images = out / "images"
    if not images.is_dir():
        return
    for p in images.rglob("*"):
        if p.is_file() and p.resolve() not in keep:
            p.unlink()


def _metrics(P: Params, kb: Any, summ: pd.DataFrame, done: dict, build: dict, feat: dict,
             feat_s: float, leak: Any, n_external: int) -> dict:
    df = kb.df
    per_source = {s: int((df.source == s).sum()) for s in kb.sources()}
    per_cat: dict[str, dict[str, int]] = {}
    for (s, c), n in df.groupby(["source", "category"]).size().items():
        per_cat.setdefault(s, {})[c or "(none)"] = int(n)
    all_rows = list(done.values())
    trial_s = [r.get("trial_s") for r in all_rows if r.get("trial_s") is not None]
    acc = sum(bool(r["accepted"]) for r in all_rows)
    per_worker = (60.0 * acc / sum(trial_s)) if trial_s and sum(trial_s) > 0 else None
    wall_rate = (60.0 * build["accepted_run"] / build["wall_s"]
                 if build["trials_run"] and build["wall_s"] > 0 else None)
    sim_rows = [r for r in all_rows if r["source"] == "sim"]
    sim_acc = sum(bool(r["accepted"]) for r in sim_rows)
    sim_s = sum(r.get("trial_s") or 0.0 for r in sim_rows)
    sim_rate = 60.0 * sim_acc / sim_s if sim_s > 0 else None
    return {
        "records": int(len(df)),
        "records_per_source": per_source,
        "records_per_category": per_cat,
        "standin_records": int(df.standin.sum()),
        "external_real_records": n_external,
        "categories": {s: sorted(v) for s, v in per_cat.items()},
        "unseen_categories_covered": sorted({c for c in df.category if c and _known(c)
                                             and get_category(c).split == "unseen"}),
        "acceptance_rate_per_source": {
            s: round(float(g.accepted_trials.sum() / max(g.trials.sum(), 1)), 4)
            for s, g in summ[summ.trials > 0].groupby("source")},
        "build": {
            "workers": P.base.workers,
            "trials_logged": len(all_rows),
            "trials_run_this_time": build["trials_run"],
            "wall_s_this_time": round(build["wall_s"], 2),
            "records_per_min_wall": None if wall_rate is None else round(wall_rate, 3),
            "records_per_min_per_worker": None if per_worker is None else round(per_worker, 3),
            "sim_records_per_min_per_worker": None if sim_rate is None else round(sim_rate, 3),
            "trial_s_mean": round(sum(trial_s) / len(trial_s), 3) if trial_s else None,
            "note": "wall rate includes renderer start-up and rejected trials; per-worker rates "
                    "are accepted records per minute of summed trial time",
        },
        "features": {
            "seconds": round(feat_s, 2),
            "encoders": {k: v.get("describe") for k, v in feat.get("encoders", {}).items()},
            "dense": feat.get("dense"),
        },
        "leakage": leak.as_dict(),
        "gripper_px_min_sim": (int(df.gripper_px.dropna().min())
                               if df.gripper_px.notna().any() else None),
        "sim_dq_median": (round(float(df.dq.dropna().median()), 4)
                          if df.dq.notna().any() else None),
        "wanted_met": bool((summ.records >= summ.wanted).all()) if len(summ) else True,
        "schema_version": _schema_version(),
        "profile": P.base.profile,
    }


def _schema_version() -> int:
    from robmrag.kb.schema import SCHEMA_VERSION

    return SCHEMA_VERSION
