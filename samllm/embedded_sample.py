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
    try:
        from importlib.resources import files

        folder = Path(str(files("samllm.sample")))
        if (folder / "01_tracks.csv.gz").is_file():
            return folder
    except (ModuleNotFoundError, TypeError):
        pass
    # An editable install made before sample/ became package data maps no `samllm.sample`: the checkout's.
    folder = Path(__file__).resolve().parent.parent / "sample"
    if (folder / "01_tracks.csv.gz").is_file():
        return folder
    raise SourceError("the embedded sample is not installed (reinstall samllm: pip install samllm)", folder)
