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
# # 33 · Pretrain: the embedded MLLM learns images and words, never a pose
#
# No Qwen2-VL weights can be had offline, so the project builds a small, randomly initialised
# Qwen2-VL-class model (tokenizer trained on the project's own prompts and the KB's texts) and
# gives it a generic stage on the knowledge base's simulation records of train instances:
# object naming ("What object is in the image?" -> the record's object name) and point
# affordance ("Can the gripper operate at (r, c)?" -> yes near the stored contact on the
# object, no far from it or off the object). No question carries a pose, so the zero-shot
# setting keeps its meaning for this model. The checkpoint is saved without a pose head.

# %% tags=["parameters"]
base: dict = {}  # help: params.yaml 'base' section (injected by robmrag.nb)
generator: dict = {}  # help: params.yaml 'generator' section
pretrain: dict = {}  # help: params.yaml 'pretrain' section
params_file: str = "params.yaml"  # help: the file the sections came from

# %%
from IPython.display import Image, display

from robmrag import config
from robmrag.stages import run_pretrain

P = config.from_sections(base=base, generator=generator, pretrain=pretrain)
result = run_pretrain(P)

# %% [markdown]
# ## Data, times, memory, losses and a train-set probe

# %%
{k: v for k, v in result.metrics.items() if k != "config"}

# %% [markdown]
# ## Loss curve

# %%
display(Image(filename=str(result.figure_path)))
