"""Where the embedded sample (two simulated highD-format recordings) lives: package data in a wheel,
`sample/` in a source checkout."""

from __future__ import annotations

from pathlib import Path

from samllm.errors import SourceError


def sample_dir() -> Path:
    """The folder holding 01_tracks.csv.gz ... 02_simulation.json (the package `samllm.sample`).

    Raises:
        SourceError: neither the installed package data nor a source checkout's `sample/` is there.
    """
    here = Path(__file__).resolve().parent
    # Installed (wheel): package data in samllm/sample/. A source checkout (editable install): ../sample/.
    for folder in (here / "sample", here.parent / "sample"):
        if (folder / "01_tracks.csv.gz").is_file():
            return folder
    raise SourceError(
        "the embedded sample is not installed (reinstall samllm: pip install samllm)", here / "sample"
    )
