"""`load_recording`: a converted recording (Parquet folder or samllm MCAP). Raw sources (highD, ROS bags)
are read by samllm.sources (`samllm.load_recording`), which sits above the store."""

from __future__ import annotations

from pathlib import Path

from samllm.errors import SourceError, SourceNotFound
from samllm.recording import Recording


def load_recording(path: Path) -> Recording:
    """Load a converted recording: a Parquet folder or a `.mcap` file written by samllm.

    Raises:
        SourceNotFound: nothing at `path`.
        SourceError: not a converted recording (raw sources: `samllm.load_recording`).
    """
    from samllm.store.mcap_reader import read_mcap
    from samllm.store.parquet import looks_like_parquet_recording, read_parquet

    path = Path(path)
    if looks_like_parquet_recording(path):
        return read_parquet(path)
    if path.is_file() and path.suffix == ".mcap":
        return read_mcap(path)
    if not path.exists():
        raise SourceNotFound("no such file or folder", path)
    raise SourceError(
        "not a converted recording (Parquet folder or .mcap); raw highD recordings and ROS bags "
        "are read by samllm.load_recording (samllm.sources)",
        path,
    )
