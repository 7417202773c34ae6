"""Recordings samllm converted, as sources: one recording (a Parquet folder or a samllm MCAP) and a folder
of them, with the one rule for what a folder of converted recordings holds (`converted_entries`), used by
both sources and so by every command, the engines' planning and `samllm replay FOLDER OUTDIR/`.

The rule (docs/converting.md, "Folders"):
- a folder that is a recording itself (recording.json + tracks table) is that recording, not a folder of
  them;
- otherwise its recordings are its Parquet recording folders `<id>/` and its samllm MCAP files `<id>.mcap`
  (a samllm.recording metadata record), in name order; names starting with "." and everything else (raw
  files, stats.json, a README, MCAPs of other programs) are not recordings and are passed over;
- `<id>/` and `<id>.mcap` are the same recording in two forms (`samllm convert --to both`): it is taken
  once, from the Parquet folder (which loads about 4x faster: 0.9 s against 3.4 s for sample recording 01);
  name an MCAP itself to read that one.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from samllm.source_api import SourceBase, SourceTask

if TYPE_CHECKING:
    from samllm.recording import Recording


def converted_entries(path: Path) -> list[Path]:
    """The converted recordings a folder holds, by the rule above: one path per recording, in name order
    (empty when `path` is no folder, is a recording itself, or holds none)."""
    from samllm.converters.detect import is_samllm_mcap
    from samllm.store.parquet import looks_like_parquet_recording

    path = Path(path)
    if not path.is_dir() or looks_like_parquet_recording(path):
        return []
    try:
        children = sorted(p for p in path.iterdir() if not p.name.startswith("."))
    except OSError:  # unreadable folder: no recordings here (the caller says what the path is not)
        return []
    found = {p.name: p for p in children if looks_like_parquet_recording(p)}
    for p in children:
        name = p.name.removesuffix(".mcap")
        if p.suffix == ".mcap" and name not in found and p.is_file() and is_samllm_mcap(p):
            found[name] = p
    return [found[name] for name in sorted(found)]


def recording_name(path: Path) -> str:
    """The recording name of a converted recording's path: 01.mcap -> 01, a Parquet folder's name."""
    path = Path(path)
    return path.name.removesuffix(".mcap") if path.suffix == ".mcap" else path.name


class ConvertedSource(SourceBase):
    """A recording converted by samllm: a Parquet folder (recording.json + tables) or a samllm MCAP."""

    name = "converted"
    label = "converted samllm recordings (a Parquet folder or a .mcap)"
    order = 10

    def looks_like(self, path: Path) -> bool:
        from samllm.converters.detect import is_samllm_mcap
        from samllm.store.parquet import looks_like_parquet_recording

        return looks_like_parquet_recording(path) or (path.is_file() and is_samllm_mcap(path))

    def count(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> int:
        return 1

    def plan(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> list[SourceTask]:
        return [SourceTask(self.name, recording_name(path), Path(path))]

    def read(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        from samllm.store.mcap_reader import read_mcap
        from samllm.store.parquet import read_parquet

        path = Path(path)
        yield read_mcap(path) if path.is_file() else read_parquet(path)


class FolderSource(SourceBase):
    """A folder of converted recordings (`converted_entries`), as `samllm convert` writes it; asked last, so
    a folder that is a highD dataset or a ROS 2 bag is read as that."""

    name = "folder"
    label = "folders of converted recordings"
    order = 90

    def looks_like(self, path: Path) -> bool:
        return bool(converted_entries(path))

    def count(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> int:
        return len(converted_entries(path))

    def plan(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> list[SourceTask]:
        # Each recording is the converted source's task: a worker reads it as it would the path alone.
        return [SourceTask(ConvertedSource.name, recording_name(p), p) for p in converted_entries(path)]

    def read(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        converted = ConvertedSource()
        for entry in converted_entries(path):
            yield from converted.read(entry)
