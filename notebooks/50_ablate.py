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
# # 50 · Ablate: one cell of Table 2 or of the top-n / K sweeps
#
# `item.name` is one entry of `ablate.items`, `<group>-<value>`: `components-<c>` (Table 2 top
# block, zero-shot: `no_retrieval`, `text_cos`, `text_imd`, `text_cos_imd`, `full`),
# `backbones-<b>` (Table 2 bottom block: `transfer`, `mllm`, `mllm_lora`, `qwen2vl`), `top_n-<n>`
# or `k-<K>` (the sweeps, on the seen split). It runs RobMRAG with that change over a fixed,
# seeded subset of the test episodes (one row per episode, failures included, resumable). An item
# whose model is not there (no pre-trained MLLM, no adapter, no Qwen2-VL checkpoint) is skipped
# with its reason recorded.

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
baselines: dict = {}  # help: params.yaml 'baselines' section (rows it may reuse)
ablate: dict = {}  # help: params.yaml 'ablate' section
serve: dict = {}  # help: params.yaml 'serve' section (where the method's neural parts run)
item: dict = {"name": "components-full"}  # help: the foreach item: {name: <group>-<value>}
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from robmrag import config
from robmrag.stages import run_ablate

P = config.from_sections(base=base, scene=scene, camera=camera, episodes=episodes,
                         rollout=rollout, encoders=encoders, retrieval=retrieval, refine=refine,
                         generator=generator, evaluate=evaluate, baselines=baselines,
                         ablate=ablate, serve=serve)
result = run_ablate(P, item["name"])

# %% [markdown]
# ## What ran (method, setting, split, subset, effective top-n / K, backends) or why it was skipped

# %%
result.summary

# %% [markdown]
# ## Pooled ASR (smallest delta, strict): sample-weighted and category-averaged, bootstrap 95%

# %%
result.pooled

# %% [markdown]
# ## Failures

# %%
result.rows.failure.fillna("success").value_counts() if len(result.rows) else "skipped"
