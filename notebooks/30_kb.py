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
# # 30 · Knowledge base: simulation, robotic and Internet sources
#
# K = {(I_e, F_ctc, F_suc, p_e, D_e)}. The simulation source keeps successful oracle pulls on the
# TRAIN instances of the seen categories (contact frame with the gripper at contact, completion
# frame, 6D pull in the camera frame, depth, mask, camera, replayable episode). The robotic and
# Internet sources are, unless real cases are imported (`kb.external_dir`), embedded STAND-INS:
# 2D-only records of new instances in another style, with an arrow sketch on the contact frame.
# The encoder features retrieval needs are stored; a leakage check (no test instance, by key or by
# content) and a twin check (no test instance closer to a KB instance than `kb.twin_threshold` by
# shape parameters) end the stage. The split report is the next stage's (`32_split`).

# %% tags=["parameters"]
base: dict = {}  # help: params.yaml 'base' section (injected by robmrag.nb)
assets: dict = {}  # help: params.yaml 'assets' section
scene: dict = {}  # help: params.yaml 'scene' section
camera: dict = {}  # help: params.yaml 'camera' section
episodes: dict = {}  # help: params.yaml 'episodes' section
rollout: dict = {}  # help: params.yaml 'rollout' section
encoders: dict = {}  # help: params.yaml 'encoders' section
kb: dict = {}  # help: params.yaml 'kb' section
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from IPython.display import Image, display

from robmrag import config
from robmrag.stages import run_kb

P = config.from_sections(base=base, assets=assets, scene=scene, camera=camera, episodes=episodes,
                         rollout=rollout, encoders=encoders, kb=kb)
result = run_kb(P)
result.kb

# %% [markdown]
# ## Records per source and category (with the acceptance rate of their trials)

# %%
result.summary

# %% [markdown]
# ## Size, throughput, features and the leakage check

# %%
{k: result.metrics[k] for k in ("records", "records_per_source", "build", "features", "leakage")}

# %% [markdown]
# ## KB browser: contact point and pull direction of records of every source (stand-ins marked)

# %%
display(Image(filename=str(result.figure_path)))
