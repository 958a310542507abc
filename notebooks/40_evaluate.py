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
# # 40 · Evaluate: one setting of Table 1
#
# Runs RobMRAG over every frozen test episode (retrieval from the instruction and the observation,
# 3D-aware refinement, pose generation, the suction pull in SAPIEN) and scores it. Every episode is
# one row, failures included (strict denominator); rows are written as they finish, so a killed
# run resumes. `item.setting` is `zero_shot` (`evaluate.zero_shot_generator`), `zero_shot_mllm`
# (the MLLM after generic pre-training only, never trained on a pose: the paper's zero-shot row),
# `all` (after LoRA fine-tuning) or `local` (the `all` rows whose predicted contact is on the
# target part where the affordance is high).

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
evaluate: dict = {}  # help: params.yaml 'evaluate' section
serve: dict = {}  # help: params.yaml 'serve' section (where the method's neural parts run)
item: dict = {"setting": "zero_shot"}  # help: the foreach item: {setting: zero_shot|zero_shot_mllm|all|local}
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from robmrag import config
from robmrag.stages import run_evaluate

P = config.from_sections(base=base, scene=scene, camera=camera, episodes=episodes,
                         rollout=rollout, encoders=encoders, retrieval=retrieval, refine=refine,
                         generator=generator, evaluate=evaluate, serve=serve)
result = run_evaluate(P, item["setting"])

# %% [markdown]
# ## Success rate per category (smallest delta, strict denominator, Wilson 95% interval)

# %%
result.table

# %% [markdown]
# ## Pooled: sample-weighted (released scripts) and category-averaged (paper's AVG), bootstrap 95%

# %%
result.pooled

# %% [markdown]
# ## Failures

# %%
result.rows.failure.fillna("success").value_counts()
