"""The multi-source manipulation knowledge base K = {(I_e, F_ctc, F_suc, p_e, D_e)}.

- :mod:`robmrag.kb.schema`: the record schema (:class:`KBRecord`), validation, schema version;
- :mod:`robmrag.kb.store`: ``index.parquet`` + images; :func:`load` -> :class:`KnowledgeBase`;
- :mod:`robmrag.kb.sim_source`: successful oracle pulls on train instances of seen categories;
- :mod:`robmrag.kb.external`: the importer of real robotic/Internet cases (format in its
  docstring) and the embedded 2D-only **stand-ins** (``robotic-standin``, ``internet-standin``);
- :mod:`robmrag.kb.features`: the stored encoder features (``features.json`` names the encoders);
- :mod:`robmrag.kb.leakage`: no test instance in the KB (instance keys and content hashes);
- :mod:`robmrag.kb.browser`: the KB browser figure.

>>> import robmrag.kb
>>> kb = robmrag.kb.load("data/kb")                      # doctest: +SKIP
>>> sims = kb.filter(source="sim", category="Door")      # doctest: +SKIP
>>> rgb = kb.image(sims[0], "ctc")                       # doctest: +SKIP
"""

from robmrag.kb.schema import (
    SCHEMA_VERSION,
    SOURCES,
    STANDIN_SOURCES,
    KBImageError,
    KBRecord,
    KBSchemaError,
    KBVersionError,
)
from robmrag.kb.store import KnowledgeBase, load, read_index, write_index

__all__ = [
    "SCHEMA_VERSION",
    "SOURCES",
    "STANDIN_SOURCES",
    "KBImageError",
    "KBRecord",
    "KBSchemaError",
    "KBVersionError",
    "KnowledgeBase",
    "load",
    "read_index",
    "write_index",
]
