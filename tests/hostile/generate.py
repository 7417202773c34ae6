"""A generator of hostile inputs (each small on disk), for tests/hostile/test_matrix.py.

`generate(folder)` writes one input per case and returns {case: path}; every case is a file or folder a
stranger could hand to samllm. Kept small: each is under 1 MB on disk and inflates within the limits the
tests set.
"""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

from samllm.store import save_mcap, save_parquet
from tests.highd_fixture import write_tiny


def _tiny(folder: Path, name: str) -> Path:
    return write_tiny(folder / name)


def _edit(path: Path, fn) -> None:
    path.write_bytes(fn(path.read_bytes()))


MAGIC = b"\x89MCAP0\r\n"


def mcap_records(path: Path) -> list:
    """Every record of an MCAP file, chunks kept whole."""
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as fh:
        return list(StreamReader(fh, emit_chunks=True).records)


def write_mcap_records(records: list, path: Path) -> None:
    """Write the data-section `records` as an MCAP without a summary section (readers then scan it)."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import DataEnd, Footer

    skip = {"DataEnd", "Footer", "Statistics", "SummaryOffset"}
    b = RecordBuilder()
    for r in records:
        if type(r).__name__ not in skip and not type(r).__name__.endswith("Index"):
            r.write(b)
    DataEnd(data_section_crc=0).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    path.write_bytes(MAGIC + b.end() + MAGIC)


def mcap_bomb(good: Path, out: Path, compression: str, inflate: int, declare: int | None = None) -> Path:
    """`good` with its first chunk grown by an unknown record of `inflate` zero bytes (small compressed)."""
    import dataclasses
    import struct
    import zlib

    from mcap.stream_reader import get_chunk_data_stream

    records = mcap_records(good)
    i = next(k for k, r in enumerate(records) if type(r).__name__ == "Chunk")
    chunk = records[i]
    stream, _ = get_chunk_data_stream(chunk)
    body = stream.read(chunk.uncompressed_size) + struct.pack("<BQ", 0x80, inflate) + b"\0" * inflate
    if compression == "zstd":
        import zstandard

        data = zstandard.ZstdCompressor().compress(body)
    else:
        import lz4.frame

        data = lz4.frame.compress(body)
    records[i] = dataclasses.replace(
        chunk,
        compression=compression,
        data=data,
        uncompressed_size=len(body) if declare is None else declare,
        uncompressed_crc=zlib.crc32(body),
    )
    write_mcap_records(records, out)
    return out


def _mcap_metadata(good: Path, out: Path, name: str, change) -> Path:
    """`good` with the metadata record `name` changed by `change(dict) -> dict`."""
    import dataclasses

    records = [
        dataclasses.replace(r, metadata=change(dict(r.metadata)))
        if type(r).__name__ == "Metadata" and r.name == name
        else r
        for r in mcap_records(good)
    ]
    write_mcap_records(records, out)
    return out


def generate(folder: Path, recording) -> dict[str, Path]:
    """Hostile inputs under `folder`; `recording` is a valid Recording used for the converted cases."""
    folder = Path(folder)
    out: dict[str, Path] = {}

    def highd(name: str, file: str, fn) -> None:
        prefix = _tiny(folder, name)
        _edit(prefix.parent / file, fn)
        out[name] = prefix

    highd("header-spaces", "07_tracks.csv", lambda b: b.replace(b"frame,id,", b" frame ,id,", 1))
    highd("header-huge", "07_tracks.csv", lambda b: b"x," * 100_000 + b"\n" + b)
    highd("cr-only", "07_tracks.csv", lambda b: b.replace(b"\n", b"\r"))
    highd("x-1e308", "07_tracks.csv", lambda b: b.replace(b"\n1,1,100.0,", b"\n1,1,1e308,", 1))
    highd("framerate-0", "07_recordingMeta.csv", lambda b: b.replace(b"\n7,25,", b"\n7,0,"))
    highd("meta-not-utf8", "07_recordingMeta.csv", lambda b: b.replace(b"Tue", b"\xff\xfe"))
    highd(
        "meta-huge-field", "07_recordingMeta.csv", lambda b: b.replace(b"Tue", b'"' + b"T" * 140_000 + b'"')
    )
    highd("frame-0", "07_tracks.csv", lambda b: b.replace(b"\n1,1,100.0,", b"\n0,1,100.0,", 1))
    highd("frame-negative", "07_tracks.csv", lambda b: b.replace(b"\n1,1,100.0,", b"\n-5,1,100.0,", 1))
    highd("id-mismatch", "07_recordingMeta.csv", lambda b: b.replace(b"\n7,", b"\n8,"))
    prefix = _tiny(folder, "gzip-bomb")
    tracks = prefix.parent / "07_tracks.csv"
    with gzip.open(prefix.parent / "07_tracks.csv.gz", "wb") as fh:
        fh.write(tracks.read_bytes() + b"\n" * (70 << 20))
    tracks.unlink()
    out["gzip-bomb"] = prefix

    good = save_mcap(recording, folder / "good.mcap")
    data = good.read_bytes()
    for name, blob in (
        ("mcap-truncated", data[: len(data) // 2]),
        ("mcap-empty", b""),
        ("mcap-magic", b"XXXX" + data[4:]),
    ):
        (folder / f"{name}.mcap").write_bytes(blob)
        out[name] = folder / f"{name}.mcap"
    # Metadata says schema v1 (the recordings tables are the same in v2), so releases before v2 read the
    # crafted files too and the before/after table compares like with like.
    v1 = _mcap_metadata(good, folder / "good-v1.mcap", "samllm.schema", lambda m: dict(m, version="1"))
    _mcap_metadata(v1, v1, "samllm.recording", lambda m: dict(m, schema_version="1"))
    for name, record, change in (
        ("mcap-meta-not-json", "samllm.recording", lambda m: dict(m, frame_rate="25 Hz")),
        ("mcap-meta-rid-list", "samllm.recording", lambda m: dict(m, recording_id='["01"]')),
        ("mcap-meta-rid-escape", "samllm.recording", lambda m: dict(m, recording_id='"../../escaped"')),
        ("mcap-schema-not-json", "samllm.schema", lambda m: dict(m, tracks_columns="[frame")),
    ):
        out[name] = _mcap_metadata(v1, folder / f"{name}.mcap", record, change)
    out["mcap-zstd-bomb"] = mcap_bomb(v1, folder / "mcap-zstd-bomb.mcap", "zstd", inflate=80 << 20)
    out["mcap-lz4-liar"] = mcap_bomb(v1, folder / "mcap-lz4-liar.mcap", "lz4", inflate=1 << 20, declare=1000)
    good.unlink()
    v1.unlink()

    def converted(name: str, change) -> None:
        conv = save_parquet(recording, folder / name / "01")
        meta_path = conv / "recording.json"
        # Schema v1 (the recordings tables are the same in v2), so samllm releases before v2 read them too.
        meta = dict(json.loads(meta_path.read_text()), schema_version=1)
        text = change(meta)
        meta_path.write_text(text if isinstance(text, str) else json.dumps(text))
        out[name] = conv

    converted("rid-escape", lambda m: dict(m, recording_id="../../escaped"))
    converted("rid-absolute", lambda m: dict(m, recording_id="/tmp/samllm-escaped"))
    converted("rid-not-string", lambda m: dict(m, recording_id=["01"]))
    converted("conv-framerate-0", lambda m: dict(m, frame_rate=0))
    converted("conv-bad-json", lambda m: "{not json")
    shutil.rmtree(folder / "tmp", ignore_errors=True)
    return out
