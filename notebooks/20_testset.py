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
# # 20 · Test set: frozen, replayable episodes
#
# For every test instance (held-out instances of the seen categories, every instance of the unseen
# ones) episodes are drawn as the released collection does (object scale, joint state, camera on a
# sphere in front of the object) and kept only if an oracle pull succeeds: contact where the
# affordance is high, direction from the true surface normal. Every trial is logged, so the
# acceptance rate per category is honest and a killed run resumes.

# %% tags=["parameters"]
base: dict = {}  # help: params.yaml 'base' section (injected by robmrag.nb)
assets: dict = {}  # help: params.yaml 'assets' section
scene: dict = {}  # help: params.yaml 'scene' section
camera: dict = {}  # help: params.yaml 'camera' section
episodes: dict = {}  # help: params.yaml 'episodes' section
rollout: dict = {}  # help: params.yaml 'rollout' section
testset: dict = {}  # help: params.yaml 'testset' section
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from IPython.display import Image, display

from robmrag import config
from robmrag.stages import run_testset

P = config.from_sections(base=base, assets=assets, scene=scene, camera=camera, episodes=episodes,
                         rollout=rollout, testset=testset)
result = run_testset(P)

# %% [markdown]
# ## Accepted episodes and oracle acceptance per category

# %%
result.summary

# %% [markdown]
# ## One accepted episode per category, with the oracle's contact point

# %%
display(Image(filename=str(result.figure_path)))
