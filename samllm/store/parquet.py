"""Parquet folder layout of a recording: tracks.parquet, agents.parquet, lanes.parquet, recording.json."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from samllm import jsontext, schema
from samllm.errors import SamllmError, SourceError, SourceNotFound
from samllm.recording import Recording
from samllm.store.atomic import atomic_dir

TABLE_FILES = {"tracks": "tracks.parquet", "agents": "agents.parquet", "lanes": "lanes.parquet"}
META_FILE = "recording.json"
EXTRA_FILE = "extra_metadata.json"


def save_parquet(rec: Recording, outdir: Path) -> Path:
    """Write `rec` into the folder `outdir` (replaced atomically as a whole). zstd, units in file metadata."""
    outdir = Path(outdir)
    from samllm.store.paths import refuse_foreign

    refuse_foreign(outdir, OUR_FILES)
    with atomic_dir(outdir) as tmp:
        write_parquet_files(rec, tmp)
    return outdir


OUR_FILES: set[str] = {*TABLE_FILES.values(), META_FILE, EXTRA_FILE}


def write_parquet_files(rec: Recording, folder: Path) -> None:
    """Write the files of `rec` into the existing (temporary) `folder`; callers make it appear atomically."""
    for name, fname in TABLE_FILES.items():
        table: pa.Table = getattr(rec, name)
        table = table.replace_schema_metadata(schema.arrow_schema(name, table.column_names).metadata)
        pq.write_table(table, folder / fname, compression="zstd", row_group_size=256 * 1024)
    (folder / META_FILE).write_text(json.dumps(rec.meta, indent=2) + "\n", encoding="utf-8")
    if rec.extra_metadata:
        (folder / EXTRA_FILE).write_text(json.dumps(rec.extra_metadata, indent=2) + "\n", encoding="utf-8")


def looks_like_parquet_recording(path: Path) -> bool:
    path = Path(path)
    return path.is_dir() and (path / META_FILE).is_file() and (path / TABLE_FILES["tracks"]).is_file()


def read_parquet(folder: Path) -> Recording:
    """Load a recording folder written by `save_parquet`, validated against the schema.

    Raises:
        SourceError: a missing or unreadable file, a schema version mismatch or a schema violation.
    """
    folder = Path(folder)
    meta_path = folder / META_FILE
    if not meta_path.is_file():
        raise SourceError(f"not a converted recording folder (no {META_FILE})", folder)
    meta = jsontext.read(meta_path)
    if not isinstance(meta, dict):
        raise SourceError("expected a JSON object", meta_path)
    version = meta.get("schema_version")
    if version not in schema.readable_versions():
        raise SourceError(
            f"written with unified schema v{version}, this samllm reads "
            + ", ".join(f"v{v}" for v in schema.readable_versions()),
            meta_path,
            column="schema_version",
        )
    tables = {}
    for name, fname in TABLE_FILES.items():
        p = folder / fname
        if not p.is_file():
            raise SourceNotFound("file not found", p)
        try:
            tables[name] = pq.read_table(p)
        except (pa.ArrowInvalid, OSError) as exc:
            raise SourceError(f"cannot read Parquet file: {exc}", p) from None
    extra = {}
    if (folder / EXTRA_FILE).is_file():
        extra = jsontext.read(folder / EXTRA_FILE)
        if not isinstance(extra, dict):
            raise SourceError("expected a JSON object", folder / EXTRA_FILE)
    try:
        return Recording(meta, tables["tracks"], tables["agents"], tables["lanes"], extra).validated(
            str(folder)
        )
    except SamllmError as exc:
        raise SourceError(str(exc), folder) from None
