"""The released PartNet-Mobility train / test ids (``assets.split: released``).

The lists of ManipLLM's released code, which RobMRAG's reads by the same names
(``robmrag/data/released_splits/``, each file's first line its provenance). :func:`released_role`
gives an id's role under RobMRAG's protocol: a seen category's ids are train or test as listed;
an unseen category is test only, so its listed train ids (Printer's 18) are not used.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

FILES = {"train": "manipllm_train_ids.tsv", "test": "manipllm_test_ids.tsv"}


def _read(name: str) -> tuple[str, dict[str, str]]:
    text = resources.files("robmrag").joinpath("data/released_splits", name).read_text()
    lines = text.splitlines()
    provenance = lines[0].removeprefix("# source:").strip()
    ids = {}
    for line in lines[2:]:
        if line.strip():
            pid, cat = line.split("\t")[:2]
            ids[pid.strip()] = cat.strip()
    return provenance, ids


@lru_cache(maxsize=1)
def released_ids() -> dict[str, dict[str, str]]:
    """``{"train": {id: category}, "test": {id: category}}``."""
    return {role: _read(f)[1] for role, f in FILES.items()}


def provenance() -> dict[str, str]:
    """Each list's source line (repository, commit, path, git blob)."""
    return {role: _read(f)[0] for role, f in FILES.items()}


def released_role(partnet_id: str, category: str, category_split: str
                  ) -> tuple[str | None, str | None]:
    """``(role, reason)``: ``("train" | "test", None)``, or ``(None, why it is not used)``: an id
    the lists do not hold, one they list under another category than the folder's
    ``model_cat``, or an unseen category's train id."""
    ids = released_ids()
    listed = ids["test"].get(partnet_id) or ids["train"].get(partnet_id)
    if listed is not None and listed != category:
        return None, f"the released lists give id {partnet_id} as {listed}, meta.json as {category}"
    if partnet_id in ids["test"]:
        return "test", None
    if partnet_id in ids["train"]:
        if category_split == "unseen":
            return None, ("a released train id of an unseen category (RobMRAG's unseen "
                          "categories are test only)")
        return "train", None
    return None, "not among the released split's ids"


def categories_without(role: str, categories: list[str]) -> list[str]:
    """The ``categories`` with no id of ``role`` in the released lists (Toaster has no test
    id)."""
    have = set(released_ids()[role].values())
    return [c for c in categories if c not in have]
