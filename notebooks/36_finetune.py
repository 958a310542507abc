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
# Every train simulation record of the KB becomes a sample built as at test time: its
# observation and instruction, the best retrieved record of the same object from another
# instance (visual cosine then Instance Matching Distance on the stored features; refinement
# skipped) with its pose drawn, its completion frame and its values; the target is the record's
# own contact and gripper directions. Only the LoRA adapters and a new pose head train, from
# the pretrained checkpoint; they are saved to `data/finetune/seed<s>/adapter` (one per training seed) for the All and Local
# settings.

# %% tags=["parameters"]
base: dict = {}  # help: params.yaml 'base' section (injected by robmrag.nb)
retrieval: dict = {}  # help: params.yaml 'retrieval' section
generator: dict = {}  # help: params.yaml 'generator' section
finetune: dict = {}  # help: params.yaml 'finetune' section
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from IPython.display import Image, display

from robmrag import config
from robmrag.stages import run_finetune

P = config.from_sections(base=base, retrieval=retrieval, generator=generator, finetune=finetune)
result = run_finetune(P)

# %% [markdown]
# ## Data, times, memory, final losses and a train-set probe

# %%
{k: v for k, v in result.metrics.items() if k != "config"}

# %% [markdown]
# ## Training curves: pretraining, L_MLM and L_pose

# %%
display(Image(filename=str(result.figure_path)))
