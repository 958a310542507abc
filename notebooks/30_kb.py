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
# content), a split report (each test instance's nearest KB instance by shape parameters and by the
# retrieval's own IMD) and a twin check (no test instance closer to a KB instance than
# `kb.twin_threshold`) end the stage.

# %% tags=["parameters"]
base: dict = {}  # help: params.yaml 'base' section (injected by robmrag.nb)
assets: dict = {}  # help: params.yaml 'assets' section
scene: dict = {}  # help: params.yaml 'scene' section
camera: dict = {}  # help: params.yaml 'camera' section
episodes: dict = {}  # help: params.yaml 'episodes' section
rollout: dict = {}  # help: params.yaml 'rollout' section
encoders: dict = {}  # help: params.yaml 'encoders' section
kb: dict = {}  # help: params.yaml 'kb' section
retrieval: dict = {}  # help: params.yaml 'retrieval' section (the split report's retrieval)
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from IPython.display import Image, display

from robmrag import config
from robmrag.stages import run_kb

P = config.from_sections(base=base, assets=assets, scene=scene, camera=camera, episodes=episodes,
                         rollout=rollout, encoders=encoders, kb=kb, retrieval=retrieval)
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

# %% [markdown]
# ## Split report: each test instance's distance to the KB (parameters and retrieval IMD)

# %%
import pandas as pd  # noqa: E402

split = pd.read_json(P.base.reports / "metrics/split.json", typ="series")
pd.DataFrame(split["per_category"]).set_index("category")

# %%
display(Image(filename=str(P.base.reports / "figures/split.png")))
