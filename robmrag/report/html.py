"""The report as a reader of the paper expects it: one standalone HTML page, no code.

:func:`report_page` assembles :class:`Section` fragments (styled tables, embedded figures,
paragraphs) under a header that names the profile, the episode counts, the backends (stand-ins
as such) and the commit. The report notebook displays the same fragments, so the executed
notebook and ``reports/report.html`` show the same content.

Table 1 (:func:`table1_html`) follows the paper's layout: one row per method and setting,
categories as columns, the seen and unseen halves as two tables with their AVG column (the
category-averaged mean, its instance-clustered 95% interval under it), the best measured value
of each column in bold, the paper's reported rows apart below a divider and marked. Each
category cell's tooltip gives its episode count.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

#: The page's style: fits a 1400-px window (Table 1's seen half is the widest block).
CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 0 auto;
       max-width: 1360px; padding: 16px 20px 60px; color: #1d1d1f; font-size: 14px; }
h1 { font-size: 24px; margin: 8px 0 4px; } h2 { font-size: 19px; margin: 34px 0 8px;
  border-bottom: 1px solid #ddd; padding-bottom: 4px; } h3 { font-size: 15px; margin: 18px 0 6px; }
p.note, div.note { color: #555; font-size: 12.5px; max-width: 1300px; line-height: 1.45; }
div.header { background: #f6f7f9; border: 1px solid #e3e5e8; border-radius: 6px;
  padding: 10px 14px; font-size: 13px; line-height: 1.5; }
div.header dt { font-weight: 600; float: left; clear: left; width: 150px; }
div.header dd { margin-left: 160px; }
table.rm { border-collapse: collapse; font-size: 12px; margin: 6px 0 4px; }
table.rm th, table.rm td { padding: 3px 5px; border-bottom: 1px solid #eceef0;
  text-align: right; vertical-align: top; }
table.rm th { background: #f3f4f6; font-weight: 600; }
table.rm td.label, table.rm th.label { text-align: left; white-space: nowrap; }
table.rm td.text { text-align: left; max-width: 330px; white-space: normal; }
table.t1 th.cat { writing-mode: vertical-rl; transform: rotate(180deg); height: 92px;
  text-align: left; padding: 4px 2px; font-weight: 500; }
table.t1 td { min-width: 30px; } table.t1 td.avg, table.t1 th.avg { background: #f7f7fb; }
table.t1 tr.divider td { background: #fff8e6; color: #7a5b00; font-style: italic;
  text-align: left; font-size: 11.5px; border-top: 2px solid #e0c36b; }
table.t1 tr.paper td, table.t2 tr.paper td { color: #6b6b6b; font-style: italic; }
span.ci { display: block; color: #777; font-size: 10px; white-space: nowrap; }
table.t2 span.ci { white-space: normal; max-width: 150px; margin-left: auto; }
table.t2 td.label { white-space: normal; max-width: 230px; }
b.best { color: #000; }
img.fig { max-width: 100%; border: 1px solid #eee; margin: 6px 0; }
"""


@dataclass
class Section:
    """One part of the report: a heading, an HTML body and an optional note under it."""

    title: str
    body: str
    note: str = ""
    level: int = 2


def esc(text: object) -> str:
    """HTML-escaped text."""
    return html.escape(str(text), quote=True)


def _num(v: object, digits: int = 1) -> str:
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return esc(v)
    return "—" if math.isnan(f) else f"{f:.{digits}f}"


def figure_html(path: str | Path, alt: str = "", width: int | None = None) -> str:
    """An ``<img>`` with the PNG embedded (the page stands alone)."""
    p = Path(path)
    if not p.exists():
        return f"<p class='note'>(figure {esc(p.name)} not found)</p>"
    data = base64.b64encode(p.read_bytes()).decode()
    w = f" style='width:{width}px'" if width else ""
    return f"<img class='fig'{w} alt='{esc(alt or p.stem)}' src='data:image/png;base64,{data}'>"


def frame_html(df: pd.DataFrame, text_columns: Sequence[str] = (), label_columns: int = 1,
               digits: int = 1) -> str:
    """A styled table of ``df``: no index, numbers to ``digits``, ``label_columns`` left-aligned
    first columns, ``text_columns`` wrapped text."""
    if df is None or len(df) == 0:
        return "<p class='note'>(no rows)</p>"
    cols = list(df.columns)
    head = "".join(f"<th class='{'label' if i < label_columns else ''}'>{esc(c)}</th>"
                   for i, c in enumerate(cols))
    body = []
    for _, r in df.iterrows():
        cells = []
        for i, c in enumerate(cols):
            v = r[c]
            cls = "label" if i < label_columns else ("text" if c in text_columns else "")
            shown = _num(v, digits) if isinstance(v, int | float) and not isinstance(v, bool) \
                else ("—" if v is None or (isinstance(v, float) and math.isnan(v)) else esc(v))
            if isinstance(v, int) and not isinstance(v, bool):
                shown = str(v)
            cells.append(f"<td class='{cls}'>{shown}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return (f"<table class='rm'><thead><tr>{head}</tr></thead><tbody>" + "".join(body)
            + "</tbody></table>")


def _row_name(label: str) -> tuple[str, str]:
    """(short name, tooltip) of a Table 1 row label such as ``ram: RAM (Kuang et al. 2024)
    (zero-shot) [measured]``."""
    base, _, tag = label.partition(" [")
    tag = tag.rstrip("]")
    name, _, what = base.partition(": ")
    if "mean of" in tag:
        name += " †"
    return name, (what or base) + (f" [{tag}]" if tag else "")


def table1_html(t1: pd.DataFrame, averages: pd.DataFrame, split: str, categories: Sequence[str]
                ) -> str:
    """One half of Table 1 (``split``: ``seen`` or ``unseen``) in the paper's layout.

    Args:
        t1: :func:`robmrag.report.tables.table1`'s numeric frame.
        averages: :func:`robmrag.report.tables.averages_table`'s frame (the AVG intervals).
        split: Which half.
        categories: The categories of this half, in column order.
    """
    from robmrag.report.tables import MEASURED, PAPER

    avg_col = f"{split} AVG"
    asr = t1[t1.kind == "ASR %"]
    ns = t1[t1.kind == "n"]
    measured, paper = asr[asr.source == MEASURED], asr[asr.source == PAPER]
    from robmrag.report.tables import present_categories

    cols, absent = present_categories(t1, [c for c in categories if c in t1.columns])
    best = {c: measured[c].max(skipna=True) for c in [*cols, avg_col]}
    a = averages[(averages.source == MEASURED) & (averages.split == split)
                 & averages.average.str.startswith("category-averaged")
                 & averages["train seed"].astype(str).isin(["—", "mean"])]
    ci = {r.setting: (r.lo, r.hi) for _, r in a.iterrows()}
    n_of = {r.setting: r for _, r in ns.iterrows()}

    def cell(v: float, col: str, n: float | None, bold_ok: bool, extra: str = "",
             cls: str = "") -> str:
        shown = _num(v)
        if bold_ok and not math.isnan(float(v)) and not math.isnan(float(best[col])) \
                and float(best[col]) > 0 and abs(float(v) - float(best[col])) < 1e-9:
            shown = f"<b class='best'>{shown}</b>"
        title = f" title='n = {int(n)} episodes'" if n is not None and not math.isnan(n) else ""
        return f"<td class='{cls}'{title}>{shown}{extra}</td>"

    head = ("<tr><th class='label'>method (setting)</th>"
            + "".join(f"<th class='cat'>{esc(c)}</th>" for c in cols)
            + "<th class='avg'>AVG<span class='ci'>95% CI</span></th></tr>")
    rows = []
    for label, r in measured.iterrows():
        name, tip = _row_name(str(label))
        nrow = n_of.get(r.setting)
        lo_hi = ci.get(r.setting)
        extra = (f"<span class='ci'>[{_num(lo_hi[0])}, {_num(lo_hi[1])}]</span>"
                 if lo_hi is not None else "")
        n_avg = None if nrow is None else float(nrow[avg_col])
        rows.append(f"<tr><td class='label' title='{esc(tip)}'>{esc(name)}</td>"
                    + "".join(cell(r[c], c, None if nrow is None else float(nrow[c]), True)
                              for c in cols)
                    + cell(r[avg_col], avg_col, n_avg, True, extra, "avg") + "</tr>")
    if len(paper):
        rows.append(f"<tr class='divider'><td colspan='{len(cols) + 2}'>Reported in the paper "
                    "(PartNet-Mobility objects, Qwen2-VL-7B): not measured here</td></tr>")
        for label, r in paper.iterrows():
            name, tip = _row_name(str(label))
            rows.append(f"<tr class='paper'><td class='label' title='{esc(tip)}'>"
                        f"{esc(name)} (paper)</td>"
                        + "".join(f"<td>{_num(r[c], 1)}</td>" for c in cols)
                        + f"<td class='avg'>{_num(r[avg_col], 1)}</td></tr>")
    note = ("" if not absent else "<p class='note'>No test episodes (left out): "
            + esc(", ".join(absent)) + ".</p>")
    return (f"<table class='rm t1'><thead>{head}</thead><tbody>" + "".join(rows)
            + "</tbody></table>" + note)


def table2_html(t2: pd.DataFrame) -> str:
    """Table 2 with its paired differences (:func:`robmrag.report.tables.table2`'s frame)."""
    from robmrag.report.tables import PAPER

    if t2 is None or len(t2) == 0:
        return "<p class='note'>(no ablation rows)</p>"
    head = ("<tr><th class='label'>block</th><th class='label'>row</th>"
            "<th>seen ASR<span class='ci'>95% CI</span></th>"
            "<th>unseen ASR<span class='ci'>95% CI</span></th><th>n seen / unseen</th>"
            "<th>Δ seen vs full (pp)<span class='ci'>paired 95% CI</span></th>"
            "<th>Δ unseen vs full (pp)<span class='ci'>paired 95% CI</span></th>"
            "<th>McNemar p</th><th>MDE (pp)</th></tr>")

    def val(r: pd.Series, s: str) -> str:
        ci = r.get(f"{s} 95% CI")
        ci_s = "" if not isinstance(ci, str) or ci == "—" else f"<span class='ci'>{esc(ci)}</span>"
        return f"<td>{_num(r[f'{s} ASR % (cat-avg)'])}{ci_s}</td>"

    def diff(r: pd.Series, s: str) -> str:
        v = r.get(f"Δ {s} (pp)")
        ci = r.get(f"Δ {s} 95% CI")
        ci_s = "" if not isinstance(ci, str) or ci == "—" else f"<span class='ci'>{esc(ci)}</span>"
        shown = _num(v)
        if shown not in ("—",) and not shown.startswith("-"):
            shown = "+" + shown
        return f"<td>{shown if shown != '+—' else '—'}{ci_s}</td>"

    rows = []
    for _, r in t2.iterrows():
        paper = r.source == PAPER
        cls = " class='paper'" if paper else ""
        n = "—" if paper else f"{_num(r['n seen'], 0)} / {_num(r['n unseen'], 0)}"
        p = r.get("McNemar p")
        rows.append(f"<tr{cls}><td class='label'>{esc(str(r.block).split(' (')[0])}</td>"
                    f"<td class='label'>{esc(r.row)}{' (paper)' if paper else ''}</td>"
                    + val(r, "seen") + val(r, "unseen") + f"<td>{n}</td>"
                    + diff(r, "seen") + diff(r, "unseen")
                    + f"<td>{'—' if p is None or p != p else f'{float(p):.3f}'}</td>"
                    + f"<td>{_num(r.get('MDE (pp)'))}</td></tr>")
    return (f"<table class='rm t2'><thead>{head}</thead><tbody>" + "".join(rows)
            + "</tbody></table>")


def header_html(items: Sequence[tuple[str, str]]) -> str:
    """The header block: ``(term, description)`` pairs (descriptions are HTML)."""
    return ("<div class='header'><dl>"
            + "".join(f"<dt>{esc(k)}</dt><dd>{v}</dd>" for k, v in items) + "</dl></div>")


def report_page(title: str, header: str, sections: Sequence[Section]) -> str:
    """The whole page."""
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>{esc(title)}</title><style>{CSS}</style></head><body>",
             f"<h1>{esc(title)}</h1>", header]
    for s in sections:
        parts.append(f"<h{s.level}>{esc(s.title)}</h{s.level}>")
        parts.append(s.body)
        if s.note:
            parts.append(f"<div class='note'>{s.note}</div>")
    parts.append("</body></html>")
    return "\n".join(parts)
