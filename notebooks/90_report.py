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
import pandas as pd
from IPython.display import Image, Markdown, display

from robmrag import config
from robmrag.report.tables import compact
from robmrag.stages import run_report

pd.set_option("display.max_columns", 60)  # Table 1 blocks are 23 and 13 columns wide
pd.set_option("display.max_colwidth", None)  # backends and skip reasons in full
P = config.from_sections(base=base, ablate=ablate, baselines=baselines, report=report)
result = run_report(P)
display(Markdown(result.header))

# %% [markdown]
# ## Table 1 · ASR per category, test seen split (RobMRAG order; n = episodes per category)

# %%
compact(result.table1_seen)

# %% [markdown]
# ## Table 1 · ASR per category, test unseen split

# %%
compact(result.table1_unseen)

# %% [markdown]
# ## Table 1 · averages: category-averaged (the paper's AVG) and sample-weighted (the released
# scripts), instance-clustered bootstrap 95% intervals; trained settings per training seed and
# their mean (lo / hi: the lowest and highest seed)

# %%
result.averages

# %% [markdown]
# ## Table 2 · ablations: components (zero-shot) and generator backbones, with the paired
# difference against the full method on the same episodes (clustered bootstrap 95%, McNemar p,
# the smallest detectable difference)

# %%
compact(result.table2)

# %% [markdown]
# ## Why episodes failed (% of episodes; `wrong_part`: the contact was on another part than the
# instructed one; `slipped`: the suction cup let go) and the ASR at every delta

# %%
display(result.failures)
display(result.deltas)
display(Markdown(result.detectable))

# %% [markdown]
# ## The top-n and K sweeps (test seen split)

# %%
display(Image(filename=str(result.figure)))
result.sweeps

# %% [markdown]
# ## Backends of every run (stand-ins named as such) and where the references came from

# %%
display(result.backends)
result.references

# %% [markdown]
# ## Qualitative figures of the other stages

# %%
for png in result.qualitative:
    display(Markdown(f"**{png.name}**"))
    display(Image(filename=str(png)))

# %% [markdown]
# ## Files written

# %%
[str(p) for p in result.written]
