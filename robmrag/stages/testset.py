"""The ``testset`` stage: frozen, replayable test episodes, each solvable by some oracle pull.

For each category, candidate episodes (trials) are drawn from its test instances in a fixed order
(trial ``t`` uses instance ``t mod n`` and its own seed). A trial first names its instructed part
(a seeded draw among the visible movable parts), then tries the oracle strategies of
``episodes.oracles`` on it (the released negative-normal pull, then the ground-truth optimal
pull along the joint's motion); it is kept when one of them passes the acceptance test on that
part (:func:`robmrag.sim.episodes.accept_episode`), so the set is not shaped by one policy. The
first ``episodes_per_category`` accepted trials (by trial index) form the category's test
episodes; acceptance is reported per category, per accepting oracle and per rejection reason. Trials run in rounds on long-lived workers; since
a trial depends only on its index, the set is the same whatever the worker count. Every trial is
appended to ``trials.jsonl`` as it finishes, so a killed run resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from PIL import Image

from robmrag.assets import category_names, get_category, load_library, make_instruction
from robmrag.assets.instructions import part_joint_type
from robmrag.config import Params
from robmrag.parallel import TaskFailure, WorkerPool, pool_options
from robmrag.plotting import save_figure
from robmrag.runlog import json_default
from robmrag.sim.types import EpisodeSpec, Observation

FIGURE_PATH = Path("figures/testset_samples.png")
METRICS_PATH = Path("metrics/testset.json")


@dataclass(frozen=True)
class Trial:
    """One candidate episode to draw and try."""

    category: str
    trial: int
    asset_dir: str
    instance_id: str
    seed: tuple[int, ...]


@dataclass
class TestsetResult:
    """What the stage produced.

    Attributes:
        episodes: One row per accepted test episode.
        summary: Per category: split, accepted, trials, acceptance rate.
        figure_path: One accepted episode per category with the oracle contact.
    """

    episodes: pd.DataFrame
    summary: pd.DataFrame
    figure_path: Path


def testset_dir(P: Params) -> Path:
    """Where the test set lives (:func:`robmrag.config.testset_dir`)."""
    from robmrag.config import testset_dir as _testset_dir

    return _testset_dir(P)


#: The package parts a test-set trial is computed by (as the testset stage's DVC deps).
TRIAL_CODE = ("sim", "assets", "stages/testset.py", "parallel.py", "config.py")


def fingerprint(P: Params, index: pd.DataFrame, root: Path | None = None) -> str:
    """A hash of everything a trial's result depends on (for safe resumption): the seed, the
    simulator sections, the library index, the test assets' URDF bytes and the source of the
    code that runs a trial (:data:`TRIAL_CODE`)."""
    urdfs = hashlib.sha256()
    if root is not None:
        for rel in sorted(index[index.split == "test"].path):
            urdfs.update((Path(root) / rel / "mobility.urdf").read_bytes())
    from robmrag.runlog import fingerprint as log_fingerprint

    return log_fingerprint({
        "urdf": urdfs.hexdigest(),
        "seed": P.base.seed,
        "sections": {s: dataclasses.asdict(getattr(P, s))
                     for s in ("scene", "camera", "episodes", "rollout")},
        "index": index.sort_values(["category", "instance_id"]).to_dict("records"),
    }, TRIAL_CODE)


# ----------------------------------------------------------------------------- worker side
_WORLD: Any = None
_P: Params | None = None


def _init(P: Params) -> None:
    global _WORLD, _P
    from robmrag.sim.world import SimWorld

    _P = P
    _WORLD = SimWorld(P.scene, gripper_scale=P.rollout.gripper_scale)


def position_word(obs: Observation, asset: Any, link_name: str) -> str | None:
    """``top``/``bottom``/``left``/``right``/``middle`` when several visible parts share the
    target's semantic (e.g. three drawers), from their image centroids; else ``None``."""
    try:
        semantic = asset.part(link_name).semantic
    except KeyError:
        return None
    cents: dict[str, tuple[float, float]] = {}
    for p in asset.parts:
        if p.semantic != semantic or p.link_name not in obs.link_names:
            continue
        m = obs.link_seg == obs.link_names.index(p.link_name)
        if m.sum() >= 20:
            r, c = np.nonzero(m)
            cents[p.link_name] = (float(r.mean()), float(c.mean()))
    if len(cents) < 2 or link_name not in cents:
        return None
    rows = np.array([v[0] for v in cents.values()])
    cols = np.array([v[1] for v in cents.values()])
    names = list(cents)
    vertical = np.ptp(rows) >= np.ptp(cols)
    key = rows if vertical else cols
    order = list(np.argsort(key))
    rank = order.index(names.index(link_name))
    if rank == 0:
        return "top" if vertical else "left"
    if rank == len(names) - 1:
        return "bottom" if vertical else "right"
    return "middle"


def _run_trial(t: Trial) -> dict:
    from robmrag.assets import load_asset
    from robmrag.sim.episodes import accept_episode, sample_episode
    from robmrag.sim.world import dof_joint_names

    assert _P is not None and _WORLD is not None
    P, world = _P, _WORLD
    row: dict[str, Any] = {"category": t.category, "trial": t.trial, "instance_id": t.instance_id,
                           "accepted": False}
    try:
        asset = load_asset(t.asset_dir)
        rng = np.random.default_rng(list(t.seed))
        ep = sample_episode(asset, rng, P.episodes, f"{t.category}/{t.instance_id}/t{t.trial:04d}",
                            camera=P.camera, dof_names=dof_joint_names(asset))
        acc = accept_episode(world, asset, ep, P.episodes,
                             dataclasses.replace(P.rollout, render_final=False),
                             rng=np.random.default_rng([*t.seed, 1]))
        o = acc.outcome
        row.update(o.row_fields(), accepted=bool(acc.accepted), oracle_pulls=acc.trials,
                   oracle=acc.episode.oracle if acc.accepted else None, rejection=acc.reason,
                   tries=acc.tries, family=asset.family)
        if acc.accepted:
            obs = acc.observation
            part = asset.part(acc.episode.target_link)
            where = position_word(obs, asset, acc.episode.target_link)
            text = make_instruction(t.category, part.semantic,
                                    np.random.default_rng([*t.seed, 2]), position=where,
                                    joint_type=part_joint_type(asset, part))
            episode = dataclasses.replace(acc.episode, instruction=text)
            row["episode"] = episode.to_dict()
            row["rgb"] = obs.rgb
            row["mask"] = (obs.object_mask * 255).astype(np.uint8)
    except Exception as e:  # noqa: BLE001 -- a trial that crashes is logged, not lost
        row.update(accepted=False, failure="crash", error=f"{type(e).__name__}: {e}")
    return row


def _lost_trial(t: Trial, f: TaskFailure) -> dict:
    """The log row of a trial whose worker kept dying (``crashed``) or hanging (``timeout``)."""
    return {"category": t.category, "trial": t.trial, "instance_id": t.instance_id,
            "accepted": False, "failure": f.kind, "rejection": f.kind,
            "error": f"{f.detail} ({f.attempts} attempts)"}


# ----------------------------------------------------------------------------- driver side
def _load_log(path: Path, fp: str) -> dict[tuple[str, int], dict]:
    from robmrag.runlog import read_log

    return read_log(path, fp, key=lambda r: (r["category"], r["trial"]))  # type: ignore[return-value]


def plan_round(done: dict[tuple[str, int], dict], cats: list[str], want: int, max_trials: int
               ) -> list[tuple[str, int]]:
    """The next trials to run: for each unfinished category, enough new trial indices (in order)
    to reach ``want`` acceptances at the acceptance rate seen so far."""
    todo = []
    for c in cats:
        mine = sorted(t for (cc, t) in done if cc == c)
        n_acc = sum(1 for t in mine if done[(c, t)]["accepted"])
        if n_acc >= want or len(mine) >= max_trials:
            continue
        rate = max(n_acc / len(mine), 0.2) if mine else 1.0
        n_new = min(max_trials - len(mine), max(1, math.ceil((want - n_acc) / rate)))
        start = (mine[-1] + 1) if mine else 0
        todo += [(c, start + i) for i in range(n_new)]
    return todo


def run_testset(P: Params) -> TestsetResult:
    """Draw and accept the test episodes; write ``data/testset`` and the metrics and figure."""
    root = Path(P.base.data_dir) / "assets"
    index = load_library(root)
    out = testset_dir(P)
    (out / "images").mkdir(parents=True, exist_ok=True)
    test = index[index.split == "test"]
    cats = [c for c in category_names() if c in set(test.category)]
    insts = {c: test[test.category == c].sort_values("instance_id") for c in cats}
    want = P.testset.episodes_per_category
    max_trials = want * P.testset.max_candidates_per_episode
    fp = fingerprint(P, index, root)
    log_path = out / "trials.jsonl"
    done = _load_log(log_path, fp)
    if done:
        print(f"testset: resuming, {len(done)} trials already in {log_path}")
    else:
        log_path.write_text(json.dumps({"fingerprint": fp}) + "\n")

    def make(c: str, t: int) -> Trial:
        rows = insts[c]
        r = rows.iloc[t % len(rows)]
        return Trial(c, t, str(root / r.path), str(r.instance_id),
                     (P.base.seed, 20, get_category(c).index, t))

    with log_path.open("a") as log, WorkerPool(_run_trial, P.base.workers, _init, (P,),
                                                on_failure=_lost_trial,
                                                **pool_options(P.base)) as pool:
        while todo := plan_round(done, cats, want, max_trials):
            tasks = [make(c, t) for c, t in todo]
            for _, row in pool.imap(
                tasks, label=f"testset trials (round of {len(tasks)})", unit="trial",
                summarize=lambda rs: f"accepted {sum(r['accepted'] for r in rs)}/{len(rs)}",
            ):
                rgb, mask = row.pop("rgb", None), row.pop("mask", None)
                if rgb is not None:
                    eid = row["episode"]["episode_id"]
                    Image.fromarray(rgb).save(out / "images" / image_name(eid))
                    Image.fromarray(mask).save(out / "images" / mask_name(eid))
                log.write(json.dumps(row, default=json_default) + "\n")
                log.flush()
                done[(row["category"], row["trial"])] = row
    return _finish(P, done, cats, want, out)


def image_name(episode_id: str) -> str:
    """The observation PNG's file name of an episode."""
    return episode_id.replace("/", "__") + ".png"


def mask_name(episode_id: str) -> str:
    """The instance-mask PNG's file name of an episode (what a method is shown beside the RGB)."""
    return episode_id.replace("/", "__") + "__mask.png"



def unopened_instances(done: dict) -> list[dict]:
    """Test instances whose every trial was rejected (no oracle pull opened their instructed
    part), with the trial count and the most frequent reason: named in the report, never just
    missing from the episodes."""
    by: dict[tuple[str, str], list[dict]] = {}
    for r in done.values():
        by.setdefault((r["category"], r["instance_id"]), []).append(r)
    out = []
    for (c, i), rs in sorted(by.items()):
        if not any(r["accepted"] for r in rs):
            reasons = pd.Series([_rejection(r) for r in rs]).value_counts()
            out.append({"category": c, "instance_id": i, "trials": len(rs),
                        "reasons": {str(k): int(v) for k, v in reasons.items()}})
    return out


def _finish(P: Params, done: dict, cats: list[str], want: int, out: Path) -> TestsetResult:
    rows, summary = [], []
    for c in cats:
        mine = [done[k] for k in sorted(k for k in done if k[0] == c)]
        acc = [r for r in mine if r["accepted"]][:want]
        for r in acc:
            rows.append({**r["episode"], "split": get_category(c).split})
        fails = pd.Series([_rejection(r) for r in mine if not r["accepted"]])
        by_oracle = pd.Series([r.get("oracle") or "" for r in mine if r["accepted"]])
        summary.append({
            "category": c, "split": get_category(c).split, "episodes": len(acc),
            "trials": len(mine), "accepted_trials": sum(r["accepted"] for r in mine),
            "acceptance_rate": round(sum(r["accepted"] for r in mine) / max(len(mine), 1), 4),
            "instances": len({r["instance_id"] for r in acc}),
            "accepted_by": {str(k): int(v) for k, v in by_oracle.value_counts().sort_index().items()},
            "rejected_by": {str(k): int(v) for k, v in fails.value_counts().sort_index().items()},
            "top_rejection": fails.value_counts().index[0] if len(fails) else "",
        })
    episodes = pd.DataFrame(rows)
    with (out / "episodes.jsonl").open("w") as f:
        for r in rows:
            f.write(json.dumps(r, default=json_default) + "\n")
    summ = pd.DataFrame(summary).set_index("category")
    short = summ[summ.episodes < want]
    if len(short):
        print(f"testset: WARNING: fewer than {want} episodes for {list(short.index)}")
    out_file = P.base.reports / METRICS_PATH
    out_file.parent.mkdir(parents=True, exist_ok=True)
    out_file.write_text(json.dumps({
        "episodes": int(len(episodes)),
        "episodes_seen": int((episodes.split == "seen").sum()) if len(episodes) else 0,
        "episodes_unseen": int((episodes.split == "unseen").sum()) if len(episodes) else 0,
        "trials": int(summ.trials.sum()),
        "acceptance_rate": round(float(summ.accepted_trials.sum() / max(summ.trials.sum(), 1)), 4),
        "oracles": list(P.episodes.oracles),
        "accepted_by": _total(summ.accepted_by),
        "rejected_by": _total(summ.rejected_by),
        "per_category": summ.drop(columns=["top_rejection"]).reset_index().to_dict("records"),
        "instances_no_oracle_opened": unopened_instances(done),
    }, indent=2, sort_keys=True) + "\n")
    fig = render_testset_figure(episodes, out / "images", P.base.reports / FIGURE_PATH)
    return TestsetResult(episodes=episodes, summary=summ, figure_path=fig)


def _rejection(row: dict) -> str:
    """Why a trial was rejected: the reason ``accept_episode`` gave (``crash`` for a trial that
    crashed)."""
    return str(row.get("rejection") or row.get("failure") or "rejected")


def _total(counts: pd.Series) -> dict[str, int]:
    out: dict[str, int] = {}
    for d in counts:
        for k, v in d.items():
            out[k] = out.get(k, 0) + int(v)
    return dict(sorted(out.items()))


def load_testset(data_dir: str | Path = "data") -> list[EpisodeSpec]:
    """The frozen test episodes, in category order."""
    path = Path(data_dir) / "testset" / "episodes.jsonl"
    eps = []
    for line in path.read_text().splitlines():
        d = json.loads(line)
        d.pop("split", None)
        eps.append(EpisodeSpec.from_dict(d))
    return eps


def render_testset_figure(episodes: pd.DataFrame, images: Path, out_path: Path,
                          ncols: int = 6) -> Path:
    """One accepted episode per category: its observation, the oracle contact and instruction."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    firsts = episodes.groupby("category", sort=False).head(1) if len(episodes) else episodes
    n = max(len(firsts), 1)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.0 * ncols, 3.3 * nrows))
    axes = np.atleast_1d(axes).ravel()
    for ax in axes:
        ax.axis("off")
    for ax, (_, r) in zip(axes, firsts.iterrows(), strict=False):
        ax.imshow(Image.open(images / image_name(r.episode_id)))
        row, col = r.oracle_pixel
        ax.plot([col], [row], "o", ms=7, mfc="red", mec="white", mew=1.5)
        ax.set_title(f"{r.category} [{r.split}]\n{r.instruction}", fontsize=7)
    fig.suptitle("Test set: one accepted episode per category (red: the oracle's contact pixel)",
                 fontsize=11)
    return save_figure(fig, out_path, dpi=90, rect=(0, 0, 1, 0.97))
