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
# # 45 · Baseline: one measured row of Table 1 beside RobMRAG
#
# `item.name` is one entry of `baselines.methods`, a method of the registry (`robmrag methods`
# lists them with what each stands in for). It runs on the frozen test episodes (or the seeded
# subset `baselines.episodes_per_category`) with the same simulator and success measures as
# RobMRAG, seeing only what a method may see: RGB, depth, camera, the instance mask and the
# instruction. One row per episode, failures included, resumable.

# %% tags=["parameters"]
base: dict = {}  # help: params.yaml 'base' section (injected by robmrag.nb)
scene: dict = {}  # help: params.yaml 'scene' section
camera: dict = {}  # help: params.yaml 'camera' section
episodes: dict = {}  # help: params.yaml 'episodes' section
rollout: dict = {}  # help: params.yaml 'rollout' section
encoders: dict = {}  # help: params.yaml 'encoders' section
retrieval: dict = {}  # help: params.yaml 'retrieval' section
refine: dict = {}  # help: params.yaml 'refine' section
generator: dict = {}  # help: params.yaml 'generator' section
baselines: dict = {}  # help: params.yaml 'baselines' section
serve: dict = {}  # help: params.yaml 'serve' section (where the method's neural parts run)
item: dict = {"name": "random_pixel"}  # help: the foreach item: {name: <method>}
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from robmrag import config
from robmrag.stages import run_baseline

P = config.from_sections(base=base, scene=scene, camera=camera, episodes=episodes,
                         rollout=rollout, encoders=encoders, retrieval=retrieval, refine=refine,
                         generator=generator, baselines=baselines, serve=serve)
result = run_baseline(P, item["name"])

# %% [markdown]
# ## What ran: the method, what it stands in for and how it differs, the subset, the backends

# %%
result.summary

# %% [markdown]
# ## Pooled ASR (smallest delta, strict): sample-weighted and category-averaged, clustered 95%

# %%
result.pooled

# %% [markdown]
# ## Why episodes failed

# %%
result.rows.failure.fillna("success").value_counts()
