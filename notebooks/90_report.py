# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: robmrag
#     language: python
#     name: robmrag
# ---

# %% [markdown]
# # 90 · Report: the paper's tables and figures, reproduced
#
# Built from data files only (the rows of `evaluate@<setting>` and `ablate@<item>`, the paper's
# reported numbers in `robmrag/data/paper_results.yaml`, the figures other stages wrote). The
# paper's numbers are separate rows marked **reported in the paper**; they come from
# PartNet-Mobility and Qwen2-VL-7B, ours from this profile's assets and backends (named below).

# %% tags=["parameters"]
base: dict = {}  # help: params.yaml 'base' section (injected by robmrag.nb)
ablate: dict = {}  # help: params.yaml 'ablate' section (which items to report)
baselines: dict = {}  # help: params.yaml 'baselines' section (which baselines to report)
report: dict = {}  # help: params.yaml 'report' section
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from IPython.display import HTML, display

from robmrag import config
from robmrag.stages import run_report

P = config.from_sections(base=base, ablate=ablate, baselines=baselines, report=report)
result = run_report(P)
display(HTML(f"<style>{result.css}</style>" + result.page_header))

# %% [markdown]
# The sections below are those of `reports/report.html` (written by the stage, one standalone
# page); the tables' data are in `reports/tables/`, the headline numbers in
# `reports/metrics/summary.json`.

# %%
for section in result.sections:
    display(HTML(f"<h2>{section.title}</h2>{section.body}"
                 + (f"<div class='note'>{section.note}</div>" if section.note else "")))
