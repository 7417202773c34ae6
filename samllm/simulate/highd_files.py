"""Write highD tables as the three CSV files (optionally gzip-compressed), atomically and reproducibly."""

from __future__ import annotations

import gzip
import io
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv

from samllm.converters import highd_layout as layout
from samllm.simulate.to_highd import HighDTables

# Column order is highD's (samllm.converters.highd_layout); kept as tuples under their old names.
TRACKS_COLUMNS = tuple(layout.TRACKS_COLUMNS)
TRACKS_META_COLUMNS = tuple(layout.TRACKS_META_COLUMNS)
RECORDING_META_COLUMNS = tuple(layout.RECORDING_META_COLUMNS)


def _csv_bytes(columns: dict[str, np.ndarray], names: tuple[str, ...]) -> bytes:
    table = pa.table({k: pa.array(np.asarray(columns[k])) for k in names})
    buf = io.BytesIO()
    buf.write((layout.header(names) + "\n").encode())
    pcsv.write_csv(table, buf, write_options=pcsv.WriteOptions(include_header=False, quoting_style="none"))
    return buf.getvalue()


def _recording_meta_bytes(meta: dict) -> bytes:
    values = []
    for k in RECORDING_META_COLUMNS:
        v = meta[k]
        values.append(repr(float(v)) if isinstance(v, float) else str(v))
    return (layout.header(RECORDING_META_COLUMNS) + "\n" + ",".join(values) + "\n").encode()


def write_highd(
    tables: HighDTables,
    outdir: Path,
    recording_id: int,
    compress: bool = False,
    extra: dict[str, bytes] | None = None,
) -> Path:
    """Write `XX_recordingMeta.csv`, `XX_tracksMeta.csv`, `XX_tracks.csv` (`.csv.gz` with `compress`).

    Files are written into a temporary folder inside `outdir` and renamed into place, tracks last (the
    file readers look for), so a crash never leaves a half-written recording. gzip members carry no
    name and mtime 0, so the same tables give the same bytes.

    Args:
        extra: more files to place next to them (name -> content), e.g. the simulation settings.

    Returns:
        The recording prefix `outdir/XX`.
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    rid = f"{recording_id:02d}"
    contents = {
        **(extra or {}),
        layout.file_name(rid, layout.RECORDING_META, compress): _recording_meta_bytes(tables.recording_meta),
        layout.file_name(rid, layout.TRACKS_META, compress): _csv_bytes(
            tables.tracks_meta, TRACKS_META_COLUMNS
        ),
        layout.file_name(rid, layout.TRACKS, compress): _csv_bytes(tables.tracks, TRACKS_COLUMNS),
    }
    tmp = Path(tempfile.mkdtemp(prefix=f".{rid}-", dir=outdir))
    try:
        for name, data in contents.items():
            if name.endswith(".gz"):
                with (
                    open(tmp / name, "wb") as raw,
                    gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0) as gz,
                ):
                    gz.write(data)
            else:
                (tmp / name).write_bytes(data)
        for name in contents:
            os.replace(tmp / name, outdir / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return outdir / rid
