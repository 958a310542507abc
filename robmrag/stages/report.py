"""The ``report`` stage: the paper's Table 1, Table 2, the top-n / K figure, the qualitative figures.

Reads ONLY data files: ``data/evaluate/<setting>/rows.jsonl`` for each setting present,
``data/ablate/<item>/{rows.jsonl,summary.json}`` for each of ``ablate.items``, the paper's numbers
(``report.paper_results``) and the PNGs other stages wrote under ``reports/figures/``. Writes

- ``reports/tables/table1.{md,tex,csv}``: per-category ASR of every setting present (30 columns in
  the RobMRAG order), seen / unseen averages both ways, ``n`` per category, bootstrap intervals of
  the averages (``table1_averages.csv``), the paper's rows beside ours;
- ``reports/tables/table2.{md,tex,csv}``: component and backbone rows, measured and the paper's;
- ``reports/tables/sweeps.{md,tex,csv}`` and ``reports/figures/ablation_topn_k.png``;
- ``reports/metrics/report.json``: the headline averages (every setting, ablation, failure rate);
- ``reports/metrics/summary.json``: the few numbers ``dvc metrics show`` / ``diff`` print
  (:func:`summary_metrics`);
- ``reports/plots/*.csv``: the data of the plots ``dvc.yaml`` declares (the top-n and K sweeps,
  per-category ASR of the main settings; :func:`plot_tables`).

``reports/report.html`` is the reader's page (:mod:`robmrag.report.html`); the report notebook
displays the same sections.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from robmrag.evaluate.config import SETTINGS
from robmrag.report import figures, html, tables

# folders and files inside the run's reports folder (``base.reports``)
TABLES = Path("tables")
FIGURES = Path("figures")
PLOTS = Path("plots")
SUMMARY_PATH = Path("metrics/summary.json")
#: The settings of the headline metrics (:func:`summary_metrics`), RobMRAG's rows of Table 1,
#: and the (setting, split) pairs it reports (the paper's Local row is the seen split's).
#: (The MLLM zero-shot row is in Table 1 and ``report.json``, not here: ``dvc metrics show``
#: stays within 120 columns.)
SUMMARY_SETTINGS = ("zero_shot", "all", "local")
SUMMARY_KEYS = (("zero_shot", "seen"), ("zero_shot", "unseen"), ("all", "seen"),
                ("all", "unseen"), ("local", "seen"))
#: The short key of each setting in ``summary.json``.
SUMMARY_NAMES = {"zero_shot": "zs"}
#: The figure this stage writes (left out of the qualitative figures).
SWEEP_FIGURE = FIGURES / "ablation_topn_k.png"
#: Qualitative figures of other stages, in report order (others follow by name).
FIGURE_ORDER = ("assets_gallery", "testset_samples", "kb_browser", "retrieval_priorities",
                "refinement_example", "pretrain_loss", "finetune_losses")
#: The finetune stage's validation figure (shown in its own section).
VALIDATION_FIGURE = FIGURES / "finetune_validation.png"


@dataclass
class ReportResult:
    """What the stage produced (frames for the notebook's displays).

    Attributes:
        header: One paragraph: profile, denominator, delta, what was found.
        table1: :func:`robmrag.report.tables.table1`'s frame (numeric).
        table1_seen: Display strings of the seen block.
        table1_unseen: Display strings of the unseen block.
        averages: Averages both ways with intervals (display strings).
        table2: Table 2 for display (:func:`robmrag.report.tables.format_table2`).
        sweeps: The sweep rows (display strings).
        failures: Why episodes failed, per setting (% of episodes).
        deltas: ASR at every delta, per setting and split.
        detectable: The smallest difference the ablations can detect (a sentence).
        backends: Every backend and which runs used it.
        references: Reference sources per run (which KB source gave the reference).
        figure: The top-n / K figure.
        qualitative: The other stages' figures found.
        written: Every file written.
        page_header: The reader's page's header (HTML): profile, counts, backends, commit.
        sections: The reader's page's sections (:mod:`robmrag.report.html`), which the report
            notebook displays too.
        page: ``<reports>/report.html``.
    """

    header: str
    table1: pd.DataFrame
    table1_seen: pd.DataFrame
    table1_unseen: pd.DataFrame
    averages: pd.DataFrame
    table2: pd.DataFrame
    sweeps: pd.DataFrame
    backends: pd.DataFrame
    references: pd.DataFrame
    figure: Path
    failures: pd.DataFrame = field(default_factory=pd.DataFrame)
    deltas: pd.DataFrame = field(default_factory=pd.DataFrame)
    detectable: str = ""
    qualitative: list[Path] = field(default_factory=list)
    written: list[Path] = field(default_factory=list)
    page_header: str = ""
    sections: list[html.Section] = field(default_factory=list)
    page: Path | None = None
    css: str = html.CSS


def qualitative_figures(folder: Path = Path("reports") / FIGURES) -> list[Path]:
    """The PNGs under ``folder`` other than the sweep figure, in :data:`FIGURE_ORDER` first."""
    pngs = [p for p in sorted(folder.glob("*.png")) if p.name != SWEEP_FIGURE.name]
    rank = {n: i for i, n in enumerate(FIGURE_ORDER)}
    return sorted(pngs, key=lambda p: (rank.get(p.stem, len(rank)), p.name))


def validation_rows(data: Path) -> pd.DataFrame:
    """The finetune stage's validation rows (``<data>/finetune/validation.jsonl``; empty when
    absent, e.g. nothing was held out)."""
    path = data / "finetune" / "validation.jsonl"
    if not path.is_file():
        return pd.DataFrame()
    return pd.DataFrame([json.loads(x) for x in path.read_text().splitlines() if x.strip()])


def validation_caption(rows: pd.DataFrame, delta: float) -> str:
    """What the validation table shows, with its sample counts."""
    if not len(rows):
        return ("No validation: no train instance was held out "
                "(pretrain.validation_instances_per_category).")
    n, k = rows.episode_id.nunique(), len(rows[["category", "instance_id"]].drop_duplicates())
    return (f"{n} episodes: the KB records of {k} train instances held out of pretraining and "
            "fine-tuning (pretrain.validation_instances_per_category), each with its best "
            "reference of a training instance (refinement skipped, as for the training samples). "
            "Contact error: distance to the record's own successful contact, in % of the image "
            "side. "
            f"ASR: the action replayed in the record's episode, success at delta {delta:g} on "
            "the instructed part, 95% intervals clustered by instance; 'vs transfer': the paired "
            "difference on the same episodes, with its interval and McNemar's exact p. An answer "
            "that does not parse is a failed episode.")


def _backend_lines(df: pd.DataFrame) -> str:
    if len(df) == 0:
        return "Backends: (no rows)\n"
    return "Backends (from the rows' `backends` field):\n\n" + "\n".join(
        f"- **{r.slot}**: {r.backend} — used by {r['used by']}" for _, r in df.iterrows()) + "\n"


def _commit() -> str:
    """The checkout's commit (``+ local changes`` when the tree differs), or why not known."""
    import subprocess

    try:
        rev = subprocess.run(["git", "rev-parse", "--short=10", "HEAD"], capture_output=True,
                             text=True, check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True, timeout=10
                               ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown (not a git checkout)"
    return rev + (" + local changes" if dirty else "")


def _page_header(P: Any, settings: dict[str, pd.DataFrame], n_line: str,
                 backends: pd.DataFrame) -> str:
    R = P.report
    den = ("strict: every test episode counts, crashes and unparseable answers are failures"
           if R.denominator == "strict" else "compatible: executed pulls only")
    import re

    # one line per backend: the same description with and without its device suffix is one
    lines = sorted({(r.slot, re.sub(r" \[[a-z0-9:]+\]$", "", str(r.backend)))
                    for _, r in backends.iterrows()})
    be = "".join(f"<li><b>{html.esc(a)}</b>: {html.esc(b)}</li>" for a, b in lines)
    return html.header_html([
        ("Profile", f"<b>{html.esc(P.base.profile)}</b> (<code>params.yaml</code>; assets: "
                    f"{html.esc(P.assets.source)}, split {html.esc(P.assets.split)}; training "
                    f"seeds {list(P.base.train_seeds)})"),
        ("Success", f"the instructed part moved by delta = {R.delta:g} in the pull's direction; "
                    f"denominator {html.esc(den)}"),
        ("Episodes", html.esc(n_line)),
        ("Backends", "Stand-ins are named as such in each description; every neural part ran "
                     "on the device its row names (the backends table at the end)."
                     f"<ul>{be}</ul>"),
        ("Commit", f"<code>{html.esc(_commit())}</code>"),
    ])


def _per_category_figure(P: Any, settings: dict[str, pd.DataFrame], avg: pd.DataFrame,
                         root: Path) -> Path:
    """RobMRAG's zero-shot (both generators) and All rows beside the strongest measured baseline
    (by the seen category-averaged ASR)."""
    a = avg[(avg.source == tables.MEASURED) & (avg.split == "seen")
            & avg.average.str.startswith("category-averaged")
            & avg["train seed"].astype(str).isin(["—", "mean"])
            & avg.setting.str.startswith(tables.BASELINE)]
    show = [s for s in ("zero_shot", "zero_shot_mllm", "all") if s in settings]
    if len(a):
        show.append(str(a.sort_values("ASR %", ascending=False).iloc[0].setting))
    labels = {"zero_shot": "RobMRAG zero-shot", "all": "RobMRAG All (seeds pooled)",
              "zero_shot_mllm": "RobMRAG zero-shot, MLLM (seeds pooled)",
              **{s: s.replace(tables.BASELINE, "") + " (strongest baseline)"
                 for s in show if s.startswith(tables.BASELINE)}}
    return figures.per_category_figure(
        {s: settings[s] for s in show}, labels, P.report.delta, root / FIGURES / "per_category.png",
        f"{P.base.profile} profile: per-category ASR", P.report.denominator == "strict")


def _galleries(P: Any, data: Path, root: Path) -> dict[str, Path]:
    """The qualitative galleries of the zero-shot and All evaluations' episode cases."""
    from robmrag.report.episodes import gallery_figure, load_cases, pick_cases
    from robmrag.report.rows import rows_path

    out = {}
    s0 = int(P.base.train_seeds[0])
    for setting, seed, label in (("zero_shot", None, "zero-shot"),
                                 ("all", s0, f"All, training seed {s0}")):
        folder = rows_path(data, setting, seed).parent / "cases"
        cases = load_cases(folder) if folder.is_dir() else []
        # drawn even with no cases (a panel that says so): the stage's outputs always exist
        groups = pick_cases(cases, P.report.delta, per_group=3)
        n = sum(len(v) for v in groups.values())
        out[setting] = gallery_figure(
            groups, root / FIGURES / f"gallery_{setting}.png", P.report.delta,
            f"RobMRAG {label}: {n} of {len(cases)} kept episodes, by outcome "
            f"(delta {P.report.delta:g})")
    return out


def _sections(t1: pd.DataFrame, avg: pd.DataFrame, t2: pd.DataFrame, sw: pd.DataFrame,
              fails: pd.DataFrame, deltas_t: pd.DataFrame, mde_line: str, cap1: str, cap2: str,
              cap3: str, per_cat: Path, galleries: dict[str, Path], sweep_fig: Path,
              backends: pd.DataFrame, refs: pd.DataFrame, others: list[Path]
              ) -> list[html.Section]:
    from robmrag.assets.categories import category_names, get_category

    cats = category_names()
    half = {s: [c for c in cats if get_category(c).split == s] for s in ("seen", "unseen")}
    legend = ("Bold: the best measured value of the column (none when all are 0). † mean of the training seeds. "
              "Hover a cell for its episode count, a method for what it is.")
    sw_show = sw.drop(columns=[c for c in ("reference",) if c in sw]) if len(sw) else sw
    out = [
        html.Section("Table 1 · ASR per category, test seen categories",
                     html.table1_html(t1, avg, "seen", half["seen"]),
                     html.esc(cap1) + " " + legend),
        html.Section("Table 1 · test unseen categories",
                     html.table1_html(t1, avg, "unseen", half["unseen"]), legend),
        html.Section("Per-category results of the main settings", html.figure_html(per_cat)),
        html.Section("Table 1 · averages both ways, with instance-clustered 95% intervals",
                     html.frame_html(tables.display_frame(avg), label_columns=3)),
        html.Section("Table 2 · ablations, paired against the full method on the same episodes",
                     html.table2_html(t2), html.esc(cap2) + "<br>" + html.esc(mde_line)),
        html.Section("Top-n and K sweeps (test seen categories)",
                     html.figure_html(sweep_fig) + html.frame_html(
                         tables.display_frame(sw_show), label_columns=2),
                     html.esc(cap3)),
        html.Section("Why episodes failed (% of episodes)",
                     html.frame_html(tables.display_frame(fails)),
                     "<code>wrong_part</code>: the contact was on another part than the "
                     "instructed one; <code>slipped</code>: the suction cup let go; "
                     "<code>off_object</code>: the contact missed the object."),
        html.Section("ASR at every delta", html.frame_html(tables.display_frame(deltas_t),
                                                           label_columns=2)),
    ]
    for setting, png in galleries.items():
        out.append(html.Section(
            f"Gallery · {'zero-shot' if setting == 'zero_shot' else 'All'}: what the method did",
            html.figure_html(png),
            "Per episode: the target observation with the predicted contact (red) and the "
            "up (green) and forward (blue) directions; the retrieved reference with its pose; "
            "the refined view with the transferred pose (when refinement chose a rotated view); "
            "the frame after the pull. Grouped by outcome: successes, then failure reasons."))
    out.append(html.Section("Figures of the other stages",
                            "".join(f"<h3>{html.esc(p.stem.replace('_', ' '))}</h3>"
                                    + html.figure_html(p) for p in others
                                    if not p.stem.startswith(("gallery_", "per_category"))
                                    and p.name != VALIDATION_FIGURE.name)))
    out.append(html.Section("Backends of every run and where the references came from",
                            html.frame_html(backends, text_columns=("backend", "used by"))
                            + html.frame_html(refs)))
    return out


def summary_metrics(averages: pd.DataFrame) -> dict:
    """The headline metrics file: RobMRAG's ASR (%) per Table 1 setting and split, the paper's
    AVG (category-averaged; the mean over training seeds for trained settings), and the test
    episodes per split. Flat keys (``zs_seen``, ``zs_unseen``, ``all_seen``, ``all_unseen``,
    ``local_seen``, ``n_seen``, ``n_unseen``), so that ``dvc metrics show`` fits 120 columns;
    everything else is in ``report.json`` and the tables."""
    a = averages[(averages.source == tables.MEASURED)
                 & averages.average.str.startswith("category-averaged")
                 & averages.setting.isin(SUMMARY_SETTINGS)
                 & averages["train seed"].astype(str).isin(["—", "mean"])]
    out: dict = {}
    for setting, split in SUMMARY_KEYS:
        sub = a[(a.setting == setting) & (a.split == split)]
        if len(sub) and not math.isnan(float(sub.iloc[0]["ASR %"])):
            key = SUMMARY_NAMES.get(setting, setting)
            out[f"{key}_{split}"] = round(float(sub.iloc[0]["ASR %"]), 1)
    for split in ("seen", "unseen"):
        # local's count is per seed ("38/13/24"): the test episodes are zero-shot's
        n = pd.to_numeric(a[a.split == split]["n episodes"], errors="coerce").max()
        if not math.isnan(float(n)):
            out[f"n_{split}"] = int(n)
    return out


def plot_tables(averages: pd.DataFrame, table1: pd.DataFrame, sweeps: pd.DataFrame
                ) -> dict[str, pd.DataFrame]:
    """The long-format data of the plots ``dvc.yaml`` declares, by file stem: ``sweep_top_n`` and
    ``sweep_k`` (value, ASR % and its interval), ``per_category`` (category, split, and one ASR
    column per main setting: RobMRAG's settings and the measured baselines, seed means)."""
    out: dict[str, pd.DataFrame] = {}
    for group in ("top_n", "k"):
        g = sweeps[sweeps.group == group] if len(sweeps) else sweeps
        if len(g):
            out[f"sweep_{group}"] = g[["value", "ASR %", "lo", "hi", "n"]].rename(
                columns={"ASR %": "asr", group: "value"}).assign(
                value=lambda d: d.value.astype(int)).sort_values("value")
    t = table1[(table1.source == tables.MEASURED) & (table1.kind == "ASR %")]
    if len(t):
        from robmrag.assets.categories import category_names, get_category

        cats = [c for c in category_names() if c in t.columns]
        rows = []
        for c in cats:
            row = {"category": c, "split": get_category(c).split}
            for _, r in t.iterrows():
                row[str(r.setting)] = r[c]
            rows.append(row)
        out["per_category"] = pd.DataFrame(rows)
    return out


def _write(path: Path, text: str, written: list[Path]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    written.append(path)


def run_report(P: Any) -> ReportResult:
    """Build every table and figure from the data files and write them."""
    R = P.report
    data = Path(P.base.data_dir)
    root = P.base.reports
    strict = R.denominator == "strict"
    seed = P.base.seed
    paper = tables.load_paper(R.paper_results)
    from robmrag.report.rows import load_baseline, load_setting_rows

    baselines = {}
    for name in P.baselines.methods:
        summary, rows = load_baseline(data, name)
        if len(rows):
            tables.baseline_label(name, summary)
            baselines[f"{tables.BASELINE}{name}"] = rows
    ours = {s: load_setting_rows(data, s) for s in SETTINGS}
    # the measured baselines above ours, as in the paper's Table 1
    settings = {**baselines, **{s: r for s, r in ours.items() if len(r)}}
    runs = [tables.load_ablation(data / "ablate" / it, it) for it in P.ablate.items]
    from robmrag.config import testset_dir

    test_file = testset_dir(P) / "episodes.jsonl"
    n_test = len(test_file.read_text().splitlines()) if test_file.exists() else None
    per_run = {s: min(len(g) for _, g in tables.seed_parts(r)) for s, r in settings.items()}
    subset = {s for s in settings if s.startswith(tables.BASELINE)
              and P.baselines.episodes_per_category is not None}
    incomplete = {s: f"{per_run[s]} of {n_test} test episodes" for s in settings
                  if s != "local" and s not in subset and n_test is not None
                  and per_run[s] < n_test}
    written: list[Path] = []
    den = ("strict denominator: every test episode, crashes and unparseable answers are failures"
           if strict else "compatible denominator: executed pulls only")
    header = (f"Profile **{P.base.profile}**; ASR (%) at delta = {R.delta:g}, {den}. "
              f"Evaluation settings found: {', '.join(settings) or 'none'}. "
              f"Ablation items: {sum(len(r.rows) > 0 for r in runs)} of {len(runs)} ran "
              f"({sum(int(len(r.rows)) for r in runs)} episode rows). "
              + "".join(f"**INCOMPLETE: evaluate@{s} has {v}.** " for s, v in incomplete.items())
              + "The paper's numbers are "
              "separate rows marked \"reported in the paper\"; they were measured on "
              "PartNet-Mobility with Qwen2-VL-7B, ours on this profile's assets and backends.")

    # ---- Table 1
    t1 = tables.table1(settings, paper, R.delta, strict, R.n_boot, seed)
    avg = tables.averages_table(settings, R.delta, strict, R.n_boot, seed, paper)
    seen_t, unseen_t = tables.format_table1(t1, "seen"), tables.format_table1(t1, "unseen")
    def _n(r: pd.DataFrame) -> str:
        parts = tables.seed_parts(r)
        g = parts[0][1]
        seeds = (f" x {len(parts)} training seeds ({', '.join(str(k) for k, _ in parts)})"
                 if parts[0][0] is not None else "")
        return (f"{len(g)} episodes ({int((g.split == 'seen').sum())} seen, "
                f"{int((g.split == 'unseen').sum())} unseen){seeds}")

    n_line = "; ".join(
        f"{s}: {_n(r)}"
        + (f", INCOMPLETE ({incomplete[s]})" if s in incomplete else "")
        for s, r in settings.items()) or "none"
    src = {f"evaluate@{s}": r for s, r in settings.items()}
    b1 = tables.backends_table(src)
    cap1 = (f"Table 1: per-category ASR (%), {P.base.profile} profile, delta {R.delta:g}, "
            f"{R.denominator} denominator. Measured: {n_line}. Paper rows: reported in the paper "
            "(Qwen2-VL-7B on PartNet-Mobility; columns mapped in the RobMRAG order).")
    _, absent = tables.present_categories(t1)
    if absent:
        cap1 += f" Categories with no test episodes (left out): {', '.join(absent)}."
    md1 = (f"# Table 1: ASR per category\n\n{cap1}\n\n## Test seen split\n\n"
           + tables.to_markdown(seen_t) + "\n\n## Test unseen split\n\n"
           + tables.to_markdown(unseen_t)
           + "\n\n## Averages, both ways, with stratified bootstrap 95% intervals\n\n"
           + tables.to_markdown(avg, index=False) + "\n\n" + _backend_lines(b1))
    _write(root / TABLES / "table1.md", md1, written)
    _write(root / TABLES / "table1.tex",
           tables.to_latex(seen_t, cap1 + " Seen split.", "tab:results-seen", resize=True)
           + tables.to_latex(unseen_t, cap1 + " Unseen split.", "tab:results-unseen",
                             resize=True)
           + tables.to_latex(avg, "Table 1 averages with bootstrap 95% intervals.",
                             "tab:results-avg", index=False), written)
    _write(root / TABLES / "table1.csv", t1.to_csv(), written)
    _write(root / TABLES / "table1_averages.csv", avg.to_csv(index=False), written)

    # ---- Table 2
    A = P.ablate
    t2 = tables.table2(runs, paper, R.delta, strict, R.n_boot, seed)
    comp_runs = {f"ablate@{r.item}": r.rows for r in runs
                 if r.summary.get("group") in ("components", "backbones")}
    b2 = tables.backends_table(comp_runs)
    cap2 = (f"Table 2: ablations, ASR (%), {P.base.profile} profile, delta {R.delta:g}, "
            f"{R.denominator} denominator; measured on a seeded subset of "
            f"{A.episodes_per_category or 'all'} test episodes per category "
            f"(seed {A.subset_seed}{', categories ' + ', '.join(A.categories) if A.categories else ''}); "
            f"component rows with the {A.components_backbone} generator (w/o retrieval: the MLLM). "
            "Paper rows: reported in the paper (components zero-shot, backbones All setting).")
    t2_show = tables.format_table2(t2)
    md2 = (f"# Table 2: ablations\n\n{cap2}\n\n" + tables.to_markdown(t2_show, index=False)
           + "\n\n" + _backend_lines(b2))
    _write(root / TABLES / "table2.md", md2, written)
    _write(root / TABLES / "table2.tex", tables.to_latex(
        t2_show.drop(columns=["item", "note"]), cap2, "tab:ablation", index=False, resize=True),
        written)
    _write(root / TABLES / "table2.csv", t2.to_csv(index=False), written)

    # ---- sweeps
    sw = tables.sweep_table(runs, R.delta, strict, R.n_boot, seed)
    sweep_runs = [r for r in runs if r.summary.get("group") in ("top_n", "k")]
    gen = sorted({tables.short_backends(r.rows).get("generator", "").split(" (")[0]
                  for r in sweep_runs if len(r.rows)} - {""})
    n_sw = f"{A.sweep_episodes_per_category or 'all'} seen episodes per category"
    title = (f"{P.base.profile} profile, test seen split, {n_sw}, generator: "
             f"{', '.join(gen) or '—'}; delta {R.delta:g}, {R.denominator}")
    # the pipeline's own top_n / K, as the other sweep's items ran with them (their summaries)
    defaults = {other: int(r.summary[other]) for r in sweep_runs
                for group, other in (("top_n", "k"), ("k", "top_n"))
                if r.summary.get("group") == group and r.summary.get(other) is not None}
    fig = figures.topn_k_figure(sw, root / SWEEP_FIGURE, paper.get("sweeps"), title, defaults)
    written.append(fig)
    cap3 = (f"Top-n and K sweeps (seen split): {title}. ASR % = sample-weighted with Wilson 95% "
            "[lo, hi]; cat-avg with bootstrap 95% [ca_lo, ca_hi]; s/episode = mean wall time. "
            "Paper: peak 62.15% at top-n = 5, best K = 6 (All setting; no curve given).")
    _write(root / TABLES / "sweeps.md", f"# Top-n / K sweeps\n\n{cap3}\n\n"
           + tables.to_markdown(sw, index=False) + "\n", written)
    _write(root / TABLES / "sweeps.tex", tables.to_latex(sw, cap3, "tab:sweeps", index=False),
           written)
    _write(root / TABLES / "sweeps.csv", sw.to_csv(index=False), written)

    # ---- outcomes: failure reasons, every delta, the detectable effect
    fails = tables.failure_table(settings)
    found = sorted({float(c.split("@", 1)[1]) for r in settings.values() for c in r.columns
                    if c.startswith("success@")})
    deltas_t = tables.delta_table(settings, found, strict)
    mde = tables.detectable_effect(t2, sw)
    mde_line = ("Smallest difference the ablations can detect (80% power, 5% level, from the "
                "paired clustered bootstrap): " + ", ".join(
                    f"{k.replace('_', ' ')} {v:.1f} pp" for k, v in mde.items()) + "."
                if mde else "No paired differences (the full method or its rows are missing).")
    _write(root / TABLES / "outcomes.md",
           "# Outcomes\n\n## Why episodes failed (% of episodes)\n\n"
           + tables.to_markdown(fails, index=False) + "\n\n## ASR at every delta\n\n"
           + tables.to_markdown(deltas_t, index=False) + f"\n\n{mde_line}\n", written)
    _write(root / TABLES / "failures.csv", fails.to_csv(index=False), written)

    # ---- backends, references, metrics
    allsrc = {**src, **{f"ablate@{r.item}": r.rows for r in runs}}
    backends = tables.backends_table(allsrc)
    refs = pd.DataFrame([{"run": k, **tables.reference_sources(v)} for k, v in allsrc.items()
                         if len(v)]).fillna(0)
    headline = {
        "profile": P.base.profile, "delta": R.delta, "denominator": R.denominator,
        "settings": {f"{r.setting}/{r.split}/{r.average.split(' ')[0]}":
                     None if math.isnan(r["ASR %"]) else round(float(r["ASR %"]), 4)
                     for _, r in avg[avg.source == tables.MEASURED].iterrows()},
        "ablations": {r.item: None if not len(r.rows) else round(
            float(r.rows[f"success@{R.delta:g}"].mean() * 100), 4) for r in runs},
        "skipped": {r.item: r.summary.get("skipped") for r in runs if not len(r.rows)},
        "failures_pct": {str(r["setting"]): {k: round(float(v), 3) for k, v in r.items()
                                             if k not in ("setting", "n", "seeds")}
                         for _, r in fails.iterrows()},
        "detectable_effect_pp": {k: round(v, 3) for k, v in mde.items()},
    }
    mpath = root / "metrics" / "report.json"
    _write(mpath, json.dumps(headline, indent=2, sort_keys=True) + "\n", written)
    _write(root / SUMMARY_PATH, json.dumps(summary_metrics(avg), indent=2) + "\n", written)
    for stem, frame in plot_tables(avg, t1, sw).items():
        _write(root / PLOTS / f"{stem}.csv", frame.to_csv(index=False), written)
    # ---- the fine-tuned MLLM's validation on held-out train instances (finetune stage)
    val = validation_rows(data)
    val_t = tables.validation_table(val, R.delta, R.n_boot)
    cap_v = validation_caption(val, R.delta)
    _write(root / TABLES / "validation.md", f"# Validation of the fine-tuned MLLM\n\n{cap_v}\n\n"
           + (tables.to_markdown(val_t, index=False) if len(val_t) else "(no rows)")
           + "\n", written)
    _write(root / TABLES / "validation.csv", val_t.to_csv(index=False), written)
    # ---- the reader's page: per-category bars, the gallery, styled tables
    per_cat = _per_category_figure(P, settings, avg, root)
    written.append(per_cat)
    galleries = _galleries(P, data, root)
    written.extend(galleries.values())
    page_header = _page_header(P, settings, n_line, backends)
    sections = _sections(t1, avg, t2, sw, fails, deltas_t, mde_line, cap1, cap2, cap3, per_cat,
                         galleries, fig, backends, refs, qualitative_figures(root / FIGURES))
    at = next(i for i, sec in enumerate(sections) if sec.title.startswith("Why episodes"))
    vfig = root / VALIDATION_FIGURE
    sections.insert(at, html.Section(
        "Validation · the fine-tuned MLLM against the transfer generator, held-out train "
        "instances", (html.figure_html(vfig) if vfig.is_file() else "")
        + (html.frame_html(tables.display_frame(val_t), label_columns=2)
           if len(val_t) else "<p>No validation rows.</p>"), html.esc(cap_v)))
    page = root / "report.html"
    page.write_text(html.report_page(f"RobMRAG benchmark report: {P.base.profile} profile",
                                     page_header, sections), encoding="utf-8")
    written.append(page)
    return ReportResult(header=header, table1=t1, table1_seen=seen_t, table1_unseen=unseen_t,
                        averages=tables.display_frame(avg), table2=t2_show,
                        sweeps=tables.display_frame(sw), failures=tables.display_frame(fails),
                        deltas=tables.display_frame(deltas_t), detectable=mde_line,
                        backends=backends, references=refs,
                        figure=fig, qualitative=qualitative_figures(root / FIGURES),
                        written=written, page_header=page_header, sections=sections, page=page)
