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
# # One episode with the library (an example, not a DVC stage)
#
# Load the KB and a test episode that `dvc repro` built, retrieve a reference for its instruction
# and observation, refine it, generate the pose, run the pull in SAPIEN and draw what happened.
# The same code is in README § "The library". Run it from the repository root:
# `jupytext --to ipynb notebooks/examples/one_episode.py` and open it in JupyterLab, or
# `python notebooks/examples/one_episode.py`.

# %% tags=["parameters"]
params_file = "params.yaml"  # help: the profile whose data the stages built
split = "seen"  # help: which test split to take the episode from
index = 0  # help: which episode of that split
out_png = "episode.png"  # help: where the figure goes

# %%
import robmrag

P = robmrag.load_params(params_file)
kb = robmrag.load_kb(P)
episode = robmrag.test_episodes(P, split=split)[index]
world = robmrag.SimWorld(P.scene, gripper_scale=P.rollout.gripper_scale)
obs = world.reset(robmrag.load_asset(episode.asset_dir), episode)
print(episode.category, "|", episode.instruction)

# %% [markdown]
# Retrieval (BM25 -> dense text -> cross-source, visual top-n, IMD) and the 3D-aware refinement
# of the reference: what the generator will be given.

# %%
method = robmrag.RobMRAGMethod(P, robmrag.MethodSpec("robmrag-transfer"), kb=kb)
ref = method.condition(obs, episode)
{k: ref.info.get(k) for k in ("priority", "reference_id", "reference_source", "refined_view",
                              "imd_original", "imd_best")}

# %% [markdown]
# The pose, the pull, and the picture.

# %%
action, info = method.predict(obs, episode)
outcome = robmrag.execute(world, obs, action, P.rollout, episode.seed)
print(outcome.failure or "success", outcome.success, f"dq {outcome.dq:.3f}")
png = robmrag.draw_episode(obs, action, method.last_views, outcome, out_png, episode=episode,
                           final_rgb=world.render().rgb)

# %%
from IPython.display import Image  # noqa: E402

Image(filename=str(png))
