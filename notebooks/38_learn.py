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
# # 38 · Learn: train a learned baseline of Table 1
#
# `item.name` is one entry of `baselines.learn`: `where2act` (per-pixel actionability and a
# pull direction, from simulated interaction trials, failures included) or `flowbot3d`
# (per-point articulation flow, from the ground-truth flow). Data come from the TRAIN instances
# of the SEEN categories only; the network is trained once per training seed.

# %% tags=["parameters"]
base: dict = {}  # help: params.yaml 'base' section (injected by robmrag.nb)
scene: dict = {}  # help: params.yaml 'scene' section
camera: dict = {}  # help: params.yaml 'camera' section
episodes: dict = {}  # help: params.yaml 'episodes' section
rollout: dict = {}  # help: params.yaml 'rollout' section
baselines: dict = {}  # help: params.yaml 'baselines' section
item: dict = {"name": "flowbot3d"}  # help: the foreach item: {name: <method>}
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from IPython.display import Image, display

from robmrag import config
from robmrag.stages import run_learn

P = config.from_sections(base=base, scene=scene, camera=camera, episodes=episodes,
                         rollout=rollout, baselines=baselines)
result = run_learn(P, item["name"])

# %% [markdown]
# ## Data, training times and losses per seed

# %%
result.metrics

# %% [markdown]
# ## Loss curves

# %%
display(Image(filename=str(result.figure_path)))
