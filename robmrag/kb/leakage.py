"""No test instance may appear in the knowledge base.

Two checks, because stand-in instances are generated separately from the library:

1. **instance keys**: no record's ``<category>/<instance_id>`` is a test instance of the asset
   library, and every simulation record's instance is a *train* instance of a seen category;
2. **content hashes**: no record's asset folder has the content of a test instance
   (:func:`asset_content_hash`: ``mobility.urdf`` with the ``<robot name>`` attribute, which
   carries the instance id, blanked, plus ``semantics.txt``). Both the hash stored in the index
   and the hash of the folder as it is now are compared.

Real imported cases have no asset folder; their ``instance_id`` (if any) is still checked.
The ``kb`` stage runs :func:`assert_no_leakage` last and fails loudly.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from robmrag.errors import RobMRAGError

_ROBOT_NAME = re.compile(rb"(<robot\b[^>]*?\bname\s*=\s*)([\"'])[^\"']*\2")


class LeakageError(RobMRAGError, AssertionError):
    """A test instance (by key or by content) is in the knowledge base."""


def asset_content_hash(folder: str | Path) -> str:
    """SHA-256 (16 hex digits) of an asset's geometry and semantics, independent of its id.

    Args:
        folder: An asset folder (``mobility.urdf``, optional ``semantics.txt``).

    Raises:
        FileNotFoundError: No ``mobility.urdf`` in ``folder``.
    """
    root = Path(folder)
    urdf = root / "mobility.urdf"
    if not urdf.is_file():
        raise FileNotFoundError(f"{urdf}: missing; cannot hash the asset {root}")
    h = hashlib.sha256()
    h.update(_ROBOT_NAME.sub(rb"\1\2\2", urdf.read_bytes()))
    sem = root / "semantics.txt"
    if sem.is_file():
        h.update(b"\0semantics\0" + sem.read_bytes())
    return h.hexdigest()[:16]


@dataclass
class LeakageReport:
    """The outcome of :func:`check_leakage`.

    Attributes:
        n_records: Records checked.
        n_test_instances: Test instances of the library compared against.
        n_hashed: Records whose asset content was compared.
        offenders: One line per problem (record, what matched).
    """

    n_records: int
    n_test_instances: int
    n_hashed: int
    offenders: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Whether nothing leaked."""
        return not self.offenders

    def as_dict(self) -> dict[str, Any]:
        """For the metrics file."""
        return {"ok": self.ok, "records": self.n_records, "test_instances": self.n_test_instances,
                "hashed_records": self.n_hashed, "offenders": self.offenders[:50]}


def library_hashes(library: pd.DataFrame, library_root: str | Path) -> dict[str, str]:
    """``<category>/<instance_id> -> content hash`` of every instance of the library index."""
    root = Path(library_root)
    return {f"{r.category}/{r.instance_id}": asset_content_hash(root / r.path)
            for r in library.itertuples()}


def check_leakage(kb: Any, library: pd.DataFrame, library_root: str | Path,
                  project_root: str | Path = ".",
                  hashes: dict[str, str] | None = None) -> LeakageReport:
    """Compare the KB's records with the library's test instances.

    Args:
        kb: A :class:`~robmrag.kb.store.KnowledgeBase` or its index DataFrame.
        library: The asset library index (``robmrag.assets.load_library``).
        library_root: The library folder (``data/assets``).
        project_root: What ``asset_dir`` paths are relative to.
        hashes: Precomputed :func:`library_hashes` (computed when omitted).

    Returns:
        The report (``ok`` false with one line per offending record).
    """
    df = kb.df if hasattr(kb, "df") else kb
    hashes = hashes if hashes is not None else library_hashes(library, library_root)
    test = library[library.split == "test"]
    test_keys = {f"{r.category}/{r.instance_id}" for r in test.itertuples()}
    train_keys = {f"{r.category}/{r.instance_id}" for r in library[library.split == "train"]
                  .itertuples()}
    test_hash = {hashes[k]: k for k in sorted(test_keys) if k in hashes}
    rep = LeakageReport(n_records=len(df), n_test_instances=len(test_keys), n_hashed=0)
    for r in df.itertuples():
        key = f"{r.category}/{r.instance_id}"
        if r.instance_id and key in test_keys:
            rep.offenders.append(f"{r.record_id}: instance {key} is a test instance")
        if r.source == "sim" and key not in train_keys:
            rep.offenders.append(f"{r.record_id}: simulation record of {key}, which is not a "
                                 "train instance of the library")
        stored = r.asset_hash if isinstance(r.asset_hash, str) and r.asset_hash else None
        now = None
        if isinstance(r.asset_dir, str) and r.asset_dir:
            folder = Path(project_root) / r.asset_dir
            if (folder / "mobility.urdf").is_file():
                now = asset_content_hash(folder)
            elif stored is None:
                rep.offenders.append(f"{r.record_id}: asset folder {folder} is missing and no "
                                     "content hash is stored; cannot check it")
        if stored or now:
            rep.n_hashed += 1
        for h, what in ((stored, "stored content hash"), (now, "asset folder content")):
            if h is not None and h in test_hash:
                rep.offenders.append(f"{r.record_id}: {what} {h} equals that of test instance "
                                     f"{test_hash[h]}")
    return rep


def assert_no_leakage(kb: Any, library: pd.DataFrame, library_root: str | Path,
                      project_root: str | Path = ".",
                      hashes: dict[str, str] | None = None) -> LeakageReport:
    """:func:`check_leakage`, raising :class:`LeakageError` listing the offenders.

    Raises:
        LeakageError: Some record is (or has the content of) a test instance.
    """
    rep = check_leakage(kb, library, library_root, project_root, hashes)
    if not rep.ok:
        lines = "\n  ".join(rep.offenders[:20])
        more = f"\n  ... and {len(rep.offenders) - 20} more" if len(rep.offenders) > 20 else ""
        raise LeakageError(f"KB leakage: {len(rep.offenders)} problem(s) against the "
                           f"{rep.n_test_instances} test instances:\n  {lines}{more}")
    return rep
