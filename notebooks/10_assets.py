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
# # 10 · Assets: articulated objects of the 30 RobMRAG categories
#
# Builds the asset library (procedural PartNet-Mobility-style folders by default, or a real
# PartNet-Mobility folder), splits instances into train/test (80/20 for the 20 seen categories,
# all test for the 10 unseen ones) and renders one instance per category with its movable parts
# outlined, so a person can check the articulation at a glance.

# %% tags=["parameters"]
base: dict = {}  # help: params.yaml 'base' section (injected by robmrag.nb)
assets: dict = {}  # help: params.yaml 'assets' section
scene: dict = {}  # help: params.yaml 'scene' section
camera: dict = {}  # help: params.yaml 'camera' section
episodes: dict = {}  # help: params.yaml 'episodes' section
rollout: dict = {}  # help: params.yaml 'rollout' section
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from IPython.display import Image, display

from robmrag import config
from robmrag.stages import run_assets

P = config.from_sections(base=base, assets=assets, scene=scene, camera=camera, episodes=episodes,
                         rollout=rollout)
result = run_assets(P)

# %% [markdown]
# ## Instances per category and split

# %%
result.counts

# %% [markdown]
# ## Gallery: one instance per category, movable parts outlined and labelled

# %%
display(Image(filename=str(result.gallery_path)))
