"""NGSIM trajectory files as a source: a `.txt` or `.csv` file (optionally `.gz`), or a folder holding
some (searched recursively). One task per file; a file holds one recording per location and 15-minute
period, known only by reading it (samllm.converters.ngsim)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from samllm.source_api import SourceBase, SourceOption, SourceTask

if TYPE_CHECKING:
    from samllm.converters.ngsim_parse import Parsed
    from samllm.recording import Recording

#: The locations `--ngsim-location` takes (samllm.converters.ngsim_layout.LOCATIONS; spelled here so that
#: loading the registry imports no numpy).
LOCATIONS = ("us-101", "i-80", "lankershim", "peachtree")

OPTIONS = (
    SourceOption(
        "ngsim_location",
        "--ngsim-location",
        "NGSIM: the site of files without a Location column whose path names none (its auxiliary and "
        "ramp lanes, its time zone).",
        type="choice",
        choices=LOCATIONS,
    ),
    SourceOption(
        "ngsim_aux_lanes",
        "--ngsim-aux-lanes",
        "NGSIM: auxiliary and ramp lanes as lanes right of the mainline, one each (default: no lane, "
        "so they give no samples).",
        type="flag",
    ),
    SourceOption(
        "ngsim_smooth",
        "--ngsim-smooth",
        "NGSIM: Gaussian smoothing of the positions per vehicle, sigma in seconds (default 0: off).",
        type="float",
        minimum=0,
        maximum=5,
        metavar="SIGMA",
    ),
)


class NGSIMSource(SourceBase):
    """NGSIM's files as they come; recordings are numbered from 1 over the path's files in name order,
    then by location and start time, for `recordings`."""

    name = "NGSIM"
    label = "NGSIM trajectory files (a .txt or .csv of the 18 published columns, or a folder of them)"
    order = 40
    options = OPTIONS

    def __init__(self) -> None:
        # count() parses a file to find its periods; the last one is kept for read() or load()
        self._cache: tuple[Path, Parsed] | None = None

    def looks_like(self, path: Path) -> bool:
        from samllm.converters.ngsim import looks_like_ngsim

        return looks_like_ngsim(Path(path))

    def _parsed(self, path: Path) -> Parsed:
        from samllm.converters.ngsim_parse import parse_file

        if self._cache is not None and self._cache[0] == path:
            return self._cache[1]
        self._cache = None
        parsed = parse_file(path)
        self._cache = (path, parsed)
        return parsed

    def count(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> int:
        from samllm.converters import ngsim

        o = ngsim.Options.of(opts)
        n = sum(len(ngsim.groups(self._parsed(p), o)) for p in ngsim.find_files(Path(path)))
        return n if recordings is None else len(set(range(1, n + 1)) & set(recordings))

    def plan(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> list[SourceTask]:
        from samllm.converters import ngsim

        if recordings is not None:  # numbers run across the files: one task reads them all
            return [SourceTask(self.name, Path(path).name, Path(path), dict(opts), frozenset(recordings))]
        return [SourceTask(self.name, p.name, p, dict(opts)) for p in ngsim.find_files(Path(path))]

    def read(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        from samllm.converters import ngsim

        o, k = ngsim.Options.of(opts), 0
        for p in ngsim.find_files(Path(path)):
            parsed = self._parsed(p)
            for g in ngsim.groups(parsed, o):
                k += 1
                if recordings is None or k in recordings:
                    yield ngsim.build_group(parsed, g, o)
            self._cache = None
            del parsed
