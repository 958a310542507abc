"""The report's figures: the top-n / K sweep (the paper's ablation figure)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from robmrag.plotting import save_figure

_PANELS = (("top_n", "top-n (retrieval candidates)"), ("k", "K (rotated views)"))


def topn_k_figure(sweeps: pd.DataFrame, out: str | Path, paper: dict | None = None,
                  title: str = "", defaults: dict[str, int] | None = None) -> Path:
    """Two panels, ASR (%) against top-n and against K, with 95% error bars.

    Each panel plots the sample-weighted ASR with its Wilson interval and the category-averaged
    ASR with its bootstrap interval (slightly offset), as :func:`robmrag.report.tables.sweep_table`
    gives them; the paper's reported peak (``paper[group]['best']``, ``asr_at_best``) is a separate
    star marker labelled "reported in the paper". A group with no rows says so in its panel.

    Args:
        sweeps: :func:`robmrag.report.tables.sweep_table`'s frame.
        out: The PNG to write.
        paper: The ``sweeps`` entry of the paper's numbers, or ``None``.
        title: The figure title (profile, split, generator, episodes).
        defaults: The pipeline's own ``top_n`` / ``k``, marked by a dotted line.

    Returns:
        ``out``.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, (group, xlabel) in zip(axes, _PANELS, strict=True):
        df = sweeps[sweeps.group == group].sort_values("value") if len(sweeps) else sweeps
        if len(df):
            x = df.value.to_numpy(dtype=float)
            y = df["ASR %"].to_numpy(dtype=float)
            err = np.vstack([y - df.lo.to_numpy(dtype=float), df.hi.to_numpy(dtype=float) - y])
            ax.errorbar(x - 0.08, y, yerr=err, fmt="o-", capsize=3, color="#1f77b4",
                        label="measured, sample-weighted (Wilson 95%)")
            yc = df["ASR % (cat-avg)"].to_numpy(dtype=float)
            errc = np.vstack([yc - df.ca_lo.to_numpy(dtype=float),
                              df.ca_hi.to_numpy(dtype=float) - yc])
            ax.errorbar(x + 0.08, yc, yerr=errc, fmt="s--", capsize=3, color="#ff7f0e",
                        alpha=0.8, label="measured, category-averaged (bootstrap 95%)")
            for xi, yi, n in zip(x, y, df.n, strict=True):
                ax.annotate(f"n={int(n)}", (xi, yi), textcoords="offset points", xytext=(4, -12),
                            fontsize=7, color="#555")
        else:
            ax.text(0.5, 0.5, f"no {group} sweep rows", transform=ax.transAxes, ha="center")
        if paper and group in paper:
            p = paper[group]
            ax.plot([p["best"]], [p["asr_at_best"]], marker="*", markersize=14, color="#d62728",
                    linestyle="none", label=f"reported in the paper: best {group}={p['best']} "
                    f"({p['asr_at_best']:.2f}%, All setting)")
        if defaults and group in defaults:
            ax.axvline(defaults[group], color="#999", linestyle=":", linewidth=1,
                       label=f"pipeline default ({group}={defaults[group]})")
        xs = [float(v) for v in (df.value if len(df) else [])]
        xs += [float(paper[group]["best"])] if paper and group in paper else []
        xs += [float(defaults[group])] if defaults and group in defaults else []
        if xs:
            ax.set_xlim(min(xs) - 0.6, max(xs) + 0.6)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel(xlabel)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="lower right")
    axes[0].set_ylabel("ASR (%), test seen split")
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, out, dpi=110)


def per_category_figure(settings: dict[str, pd.DataFrame], labels: dict[str, str], delta: float,
                        out: str | Path, title: str, strict: bool = True) -> Path:
    """Per-category ASR of the main settings, with Wilson 95% intervals, seen and unseen
    categories in two panels. Trained settings pool their training seeds' episodes (each seed
    ran the same episodes, so the interval is narrower than one seed's)."""
    from robmrag.assets.categories import category_names, get_category
    from robmrag.evaluate.metrics import per_category

    names = [s for s in settings if len(settings[s])]
    present = set().union(*(set(settings[s].category) for s in names)) if names else set()
    cats = [c for c in category_names() if c in present] or category_names()
    halves = [[c for c in cats if get_category(c).split == s] for s in ("seen", "unseen")]
    halves = [h or ["(none)"] for h in halves]
    fig, axes = plt.subplots(1, 2, figsize=(13.5, (0.09 + 0.07 * len(names)) * len(halves[0])
                                            + 1.4),
                             gridspec_kw={"width_ratios": [len(halves[0]), len(halves[1])]})
    width = 0.8 / max(1, len(names))
    colours = plt.get_cmap("tab10").colors
    for ax, half, split in zip(axes, halves, ("seen", "unseen"), strict=True):
        y = np.arange(len(half))
        for i, s in enumerate(names):
            pc = per_category(settings[s], delta, strict=strict).reindex(half)
            asr = 100 * pc.asr.to_numpy(dtype=float)
            lo, hi = 100 * pc.lo.to_numpy(dtype=float), 100 * pc.hi.to_numpy(dtype=float)
            ax.barh(y + (i - (len(names) - 1) / 2) * width, asr, width,
                    xerr=np.vstack([np.clip(asr - lo, 0, None), np.clip(hi - asr, 0, None)]),
                    color=colours[i % len(colours)], label=labels.get(s, s),
                    error_kw={"elinewidth": 0.7, "capsize": 1.5, "ecolor": "0.35"})
        ax.set_yticks(y, half, fontsize=8.5)
        ax.invert_yaxis()
        ax.set_xlim(0, 100)
        ax.set_xlabel(f"ASR (%) at delta {delta:g}, Wilson 95% interval")
        ax.set_title(f"test {split} categories", fontsize=10)
        ax.grid(axis="x", alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower right")
    fig.suptitle(title, fontsize=10.5)
    return save_figure(fig, out, rect=(0, 0, 1, 0.96))
