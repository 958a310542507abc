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
# # 36 · Fine-tune: LoRA with L = L_MLM + L_pose
#
# Every train simulation record of the KB becomes samples built as at test time: its
# observation and instruction, the best retrieved records of the same object from another
# instance (visual cosine then Instance Matching Distance on the stored features; refinement
# skipped) with their pose drawn, completion frame and values; the target is the record's
# own contact and gripper directions. Only the LoRA adapters and a new pose head train, from
# the pretrained checkpoint; they are saved to `data/finetune/seed<s>/adapter` (one per
# training seed) for the All and Local settings.
#
# Then each seed's model is **validated** on the records of the train instances that the
# pretrain stage held out of both trainings, against the training-free transfer generator (the
# zero-shot row's) and the reference's pose copied as it is, on the same inputs: contact error,
# and simulated success of each predicted action replayed in its record's episode.

# %% tags=["parameters"]
base: dict = {}  # help: params.yaml 'base' section (injected by robmrag.nb)
scene: dict = {}  # help: params.yaml 'scene' section (the validation replays)
camera: dict = {}  # help: params.yaml 'camera' section
episodes: dict = {}  # help: params.yaml 'episodes' section
rollout: dict = {}  # help: params.yaml 'rollout' section
encoders: dict = {}  # help: params.yaml 'encoders' section (the transfer generator's dense encoder)
retrieval: dict = {}  # help: params.yaml 'retrieval' section
generator: dict = {}  # help: params.yaml 'generator' section
finetune: dict = {}  # help: params.yaml 'finetune' section
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from IPython.display import Image, display

from robmrag import config
from robmrag.stages import run_finetune

P = config.from_sections(base=base, scene=scene, camera=camera, episodes=episodes,
                         rollout=rollout, encoders=encoders, retrieval=retrieval,
                         generator=generator, finetune=finetune)
result = run_finetune(P)

# %% [markdown]
# ## Data, times, memory, final losses and a train-set probe

# %%
{k: v for k, v in result.metrics.items() if k != "config"}

# %% [markdown]
# ## Training curves: pretraining, L_MLM and L_pose

# %%
display(Image(filename=str(result.figure_path)))

# %% [markdown]
# ## Validation on held-out train instances: MLLM vs the transfer generator

# %%
import pandas as pd

v = result.metrics["validation"]
d = min(P.rollout.deltas)
pd.DataFrame([
    {"generator": g, "episodes": m["n"], "contact error": m["contact_err_mean"],
     f"success@{d:g}": m[f"success@{d:g}"]["rate"], "lo": m[f"success@{d:g}"]["lo"],
     "hi": m[f"success@{d:g}"]["hi"], "no action": m["no_action"]}
    for g, m in v.get("generators", {}).items()])

# %%
pd.DataFrame({k: p[f"{d:g}"] for k, p in v.get("paired", {}).items()}).T

# %%
display(Image(filename=str(result.validation_figure)))
