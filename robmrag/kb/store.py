"""Storage of the knowledge base: ``index.parquet`` + image files + aligned feature arrays.

Layout of a KB folder (``data/kb`` in the pipeline)::

    index.parquet            one row per record (schema: robmrag.kb.schema), version in metadata
    images/<source>/<Category>/<record>__{obs,ctc,suc,mask}.png, <record>__depth.npy
    standin_assets/<source>/<Category>/ext-...   procedural instances of the stand-ins
    features/*.npy           encoder features, row i = row i of index.parquet
    features.json            encoder names/settings the features were computed with
    features.timings.json    how long encoding took (not hashed by DVC: robmrag.volatile)
    trials.jsonl             the build log (resumption; not hashed by DVC: robmrag.volatile)

:func:`load` gives a :class:`KnowledgeBase`: typed :class:`~robmrag.kb.schema.KBRecord` views,
filtering by source/category, image loading with errors that name the record and file, and the
stored features (aligned with any filtered view).
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from robmrag.kb.schema import (
    COLUMN_NAMES,
    IMAGE_COLUMNS,
    KBImageError,
    KBRecord,
    KBSchemaError,
    arrow_schema,
    check_table_schema,
    check_version,
    validate_records,
)

INDEX_FILE = "index.parquet"


def write_index(rows: Sequence[dict[str, Any]], kb_dir: str | Path) -> Path:
    """Validate ``rows`` and write ``kb_dir/index.parquet`` (schema version in its metadata).

    Raises:
        KBSchemaError: A row breaks the schema (nothing is written).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(kb_dir) / INDEX_FILE
    validate_records(rows, str(path))
    clean = []
    for r in rows:
        d = {}
        for c in COLUMN_NAMES:
            v = r[c]
            if isinstance(v, np.generic):
                v = v.item()
            if isinstance(v, float) and v != v:
                v = None
            if c == "cam2world" and v is not None:
                v = [float(x) for x in np.asarray(v, dtype=np.float64).ravel()]
            d[c] = v
        clean.append(d)
    table = pa.Table.from_pylist(clean, schema=arrow_schema())
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)
    return path


def read_index(kb_dir: str | Path) -> pd.DataFrame:
    """Read and validate ``index.parquet`` (schema version, columns, dtypes, every row).

    Raises:
        FileNotFoundError: No index in ``kb_dir``.
        KBVersionError: Another schema version.
        KBSchemaError: A column or row breaks the schema.
    """
    import pyarrow.parquet as pq

    path = Path(kb_dir) / INDEX_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no KB index; build it with `python -m robmrag.nb kb`")
    pf = pq.ParquetFile(path)
    check_version(pf.schema_arrow.metadata, str(path))
    check_table_schema(pf.schema_arrow, str(path))
    table = pf.read()
    rows = table.to_pylist()
    validate_records(rows, str(path))
    df = pd.DataFrame(rows, columns=list(COLUMN_NAMES))
    return df


class KnowledgeBase:
    """A typed, filterable view of a KB folder.

    Args:
        root: The KB folder.
        df: Its index (validated).
        rows: Positions of this view's records in the full index (features are indexed by them).

    Attributes:
        root: The KB folder.
        df: This view's rows of the index (a copy, positional index reset).
        records: One :class:`KBRecord` per row.
    """

    def __init__(self, root: Path, df: pd.DataFrame, rows: np.ndarray | None = None) -> None:
        self.root = Path(root)
        self._full = df
        self._rows = np.arange(len(df)) if rows is None else np.asarray(rows, dtype=np.int64)
        self.df = df.iloc[self._rows].reset_index(drop=True)
        self.records = [KBRecord.from_row(r) for r in self.df.to_dict("records")]
        self._features_info: dict | None = None

    # ----------------------------------------------------------------------------- views
    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[KBRecord]:
        return iter(self.records)

    def __getitem__(self, i: int) -> KBRecord:
        return self.records[i]

    def __repr__(self) -> str:
        counts = self.df.source.value_counts().to_dict() if len(self.df) else {}
        return f"KnowledgeBase({str(self.root)!r}, {len(self)} records, {counts})"

    @property
    def rows(self) -> np.ndarray:
        """Positions of this view's records in the full index (and in the feature arrays)."""
        return self._rows.copy()

    def get(self, record_id: str) -> KBRecord:
        """The record with this id (``KeyError`` naming it if absent)."""
        for r in self.records:
            if r.record_id == record_id:
                return r
        raise KeyError(f"{self.root}: no record {record_id!r}")

    def filter(self, source: str | Sequence[str] | None = None,
               category: str | Sequence[str] | None = None,
               standin: bool | None = None, has_3d: bool | None = None) -> KnowledgeBase:
        """A view of the records matching every given criterion (features stay aligned).

        Args:
            source: A source name or several.
            category: A category name or several.
            standin: Only stand-ins (``True``) or only non-stand-ins (``False``).
            has_3d: Only records with (``True``) or without (``False``) 3D pull data.
        """
        keep = np.ones(len(self.df), dtype=bool)
        if source is not None:
            srcs = [source] if isinstance(source, str) else list(source)
            keep &= self.df.source.isin(srcs).to_numpy()
        if category is not None:
            cats = [category] if isinstance(category, str) else list(category)
            keep &= self.df.category.isin(cats).to_numpy()
        if standin is not None:
            keep &= (self.df.standin.astype(bool) == standin).to_numpy()
        if has_3d is not None:
            keep &= (self.df.up_x.notna() == has_3d).to_numpy()
        kb = KnowledgeBase(self.root, self._full, self._rows[keep])
        kb._features_info = self._features_info
        return kb

    def sources(self) -> list[str]:
        """Sources present, in schema order."""
        from robmrag.kb.schema import SOURCES

        present = set(self.df.source)
        return [s for s in SOURCES if s in present]

    # ----------------------------------------------------------------------------- files
    def path(self, record: KBRecord | str, kind: str) -> Path:
        """Absolute path of a record's ``kind`` file (``obs``, ``ctc``, ``suc``, ``mask``,
        ``depth``).

        Raises:
            KBImageError: The record has no such file.
        """
        rec = self.get(record) if isinstance(record, str) else record
        if kind not in IMAGE_COLUMNS:
            raise ValueError(f"kind {kind!r}: expected one of {list(IMAGE_COLUMNS)}")
        rel = rec.images.get(kind)
        if not rel:
            raise KBImageError(f"record {rec.record_id!r} (source {rec.source!r}) has no "
                               f"{kind} file ({IMAGE_COLUMNS[kind]} is null)")
        return self.root / rel

    def image(self, record: KBRecord | str, kind: str = "obs") -> np.ndarray:
        """A record's image as an HxWx3 uint8 array (``mask``: HxW bool).

        Raises:
            KBImageError: The record has no such image, or its file is missing or corrupt; the
                message names the record and the file.
        """
        from PIL import Image, UnidentifiedImageError

        rec = self.get(record) if isinstance(record, str) else record
        p = self.path(rec, kind)
        if not p.is_file():
            raise KBImageError(f"record {rec.record_id!r}: {kind} image {p}: file missing")
        try:
            with Image.open(p) as im:
                im.load()
                arr = np.asarray(im.convert("L" if kind == "mask" else "RGB"))
        except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as e:
            raise KBImageError(
                f"record {rec.record_id!r}: {kind} image {p}: cannot be read as an image "
                f"({type(e).__name__}: {e})") from None
        if arr.shape[:2] != (rec.height, rec.width):
            raise KBImageError(f"record {rec.record_id!r}: {kind} image {p}: size "
                               f"{arr.shape[1]}x{arr.shape[0]}, index says {rec.width}x{rec.height}")
        return arr > 127 if kind == "mask" else arr

    def depth(self, record: KBRecord | str) -> np.ndarray | None:
        """A record's depth map (float32 metres along camera x), or ``None`` if it has none.

        Raises:
            KBImageError: The file is missing or not a depth array of the image's size.
        """
        rec = self.get(record) if isinstance(record, str) else record
        if "depth" not in rec.images:
            return None
        p = self.path(rec, "depth")
        if not p.is_file():
            raise KBImageError(f"record {rec.record_id!r}: depth {p}: file missing")
        try:
            d = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise KBImageError(f"record {rec.record_id!r}: depth {p}: cannot be read as .npy "
                               f"({e})") from None
        if d.shape != (rec.height, rec.width):
            raise KBImageError(f"record {rec.record_id!r}: depth {p}: shape {d.shape}, expected "
                               f"{(rec.height, rec.width)}")
        return d.astype(np.float32)

    # ----------------------------------------------------------------------------- features
    @property
    def features_info(self) -> dict:
        """``features.json`` (encoders, arrays, dense grid).

        Raises:
            FileNotFoundError: The KB has no features yet.
        """
        if self._features_info is None:
            from robmrag.kb.features import read_features_info

            self._features_info = read_features_info(self.root, n_records=len(self._full),
                                                     record_ids=list(self._full.record_id))
        return self._features_info

    def features(self, name: str, mmap: bool = True) -> np.ndarray:
        """A stored feature array, rows aligned with this view.

        Args:
            name: ``text_instruction``, ``text_object``, ``image_obs``, ``image_ctc`` or
                ``dense_obs`` (see :mod:`robmrag.kb.features`).
            mmap: Memory-map the file (the dense maps can be large).
        """
        info = self.features_info
        arrays = info["arrays"]
        if name not in arrays:
            raise KeyError(f"{self.root}/features.json: no feature array {name!r}; "
                           f"expected one of {sorted(arrays)}")
        a = np.load(self.root / arrays[name]["file"], mmap_mode="r" if mmap else None)
        return a[self._rows]

    def check_encoders(self, encoders: Any) -> None:
        """Raise if the features were computed with other encoders than ``encoders``.

        Args:
            encoders: An :class:`~robmrag.kb.config.EncodersConfig` (``params.encoders``).

        Raises:
            robmrag.kb.features.KBFeatureMismatch: Naming the kind and both settings.
        """
        from robmrag.kb.features import check_encoders

        check_encoders(self.features_info, encoders, self.root)


def load(path: str | Path = "data/kb") -> KnowledgeBase:
    """Open a KB folder (or its ``index.parquet``) as a :class:`KnowledgeBase`.

    Raises:
        FileNotFoundError: No index there.
        KBVersionError: Written with another schema version.
        KBSchemaError: The index breaks the schema.
    """
    p = Path(path)
    root = p.parent if p.suffix == ".parquet" else p
    df = read_index(root)
    return KnowledgeBase(root, df)


def records_frame(rows: Sequence[dict[str, Any]]) -> pd.DataFrame:
    """Rows as a DataFrame with the schema's columns, in order (for summaries)."""
    if not rows:
        return pd.DataFrame(columns=list(COLUMN_NAMES))
    df = pd.DataFrame(list(rows))
    missing = [c for c in COLUMN_NAMES if c not in df]
    if missing:
        raise KBSchemaError(f"rows miss columns {missing}")
    return df[list(COLUMN_NAMES)]


def save_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented, key-sorted JSON."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)
