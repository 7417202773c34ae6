"""`load_recording`: one entry point for a converted Parquet folder, a samllm MCAP file or a raw source."""

from __future__ import annotations

from pathlib import Path

from samllm.errors import SourceError, SourceNotFound
from samllm.recording import Recording


def load_recording(path: Path) -> Recording:
    """Load one recording from a Parquet folder, a `.mcap` file written by samllm, or a raw highD recording
    (converted on the fly).

    Raises:
        SourceError: the path is none of these, or it holds several raw recordings.
    """
    from samllm.store.mcap_reader import read_mcap
    from samllm.store.parquet import looks_like_parquet_recording, read_parquet

    path = Path(path)
    if looks_like_parquet_recording(path):
        return read_parquet(path)
    if path.is_file() and path.suffix == ".mcap":
        return read_mcap(path)
    from samllm.converters import highd

    if highd.looks_like_highd(path):
        found = highd.find_recordings(path)
        if len(found) != 1:
            raise SourceError(f"holds {len(found)} recordings; name one (e.g. {found[0].tracks.parent / found[0].recording_id})", path)
        return highd.read_recording(found[0])
    if not path.exists():
        raise SourceNotFound("no such file or folder", path)
    raise SourceError("not a converted recording (Parquet folder or .mcap) nor a raw highD recording", path)
