"""`load_recording`: one entry point for a converted Parquet folder, a samllm MCAP file or a raw source."""

from __future__ import annotations

from pathlib import Path

from samllm.recording import Recording


def load_recording(path: Path) -> Recording:
    """Load the one recording at `path`: a Parquet folder, a `.mcap` file written by samllm, or a raw source
    holding one recording (converted on the fly) — whatever samllm.sources reads.

    Raises:
        SourceError: nothing readable there, or several recordings (name one).
    """
    from samllm.sources import load_recording as load_one

    return load_one(Path(path))
