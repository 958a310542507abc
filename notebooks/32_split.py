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
# # 32 · Split report: how far is every test instance from the knowledge base?
#
# For each test instance: its nearest KB instance of the same category by shape-parameter
# distance (beside the median distance of a random pair of the category, the scale), and the
# retrieval's own view, the IMD of the best reference that the cascade returns on each of its test
# episodes. The stage fails when a test instance has a KB instance closer than
# `kb.twin_threshold`. It is a stage of its own so that a change of `retrieval` re-runs this
# report, not the KB.

# %% tags=["parameters"]
base: dict = {}  # help: params.yaml 'base' section (injected by robmrag.nb)
assets: dict = {}  # help: params.yaml 'assets' section
encoders: dict = {}  # help: params.yaml 'encoders' section
kb: dict = {}  # help: params.yaml 'kb' section
retrieval: dict = {}  # help: params.yaml 'retrieval' section
testset: dict = {}  # help: params.yaml 'testset' section
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from IPython.display import Image, display

from robmrag import config
from robmrag.stages import run_split

P = config.from_sections(base=base, assets=assets, encoders=encoders, kb=kb, retrieval=retrieval,
                         testset=testset)
result = run_split(P)

# %% [markdown]
# ## Per category: medians of both measures

# %%
result.report.categories.set_index("category")

# %% [markdown]
# ## Each test instance against the KB (parameter distance and best-reference IMD)

# %%
if result.figure_path is not None:
    display(Image(filename=str(result.figure_path)))
