"""One opener for every input: `open_recordings(path, **opts)` over registered `Source`s.

A source recognises its inputs by content (`looks_like`) and yields unified Recordings (`read`), one at a
time so memory stays bounded. Built in, in the order they are asked: converted recordings (a Parquet
folder or a samllm MCAP), highD (a dataset folder, a recording prefix or file), ROS 1/ROS 2 bags, and a
folder of converted recordings (as `samllm convert` writes them). A new input format is one module with a
Source and a `register_source(...)` call; every command that reads recordings (convert, info, dataset,
stats, replay) then reads it.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from samllm.errors import SourceError, SourceNotFound
from samllm.recording import Recording


@runtime_checkable
class Source(Protocol):
    """An input format: `name`, `looks_like(path)`, `count(path, recordings, **opts)`, `read(...)`."""

    name: str

    def looks_like(self, path: Path) -> bool:
        """Whether `path` is this source's input (by content and layout, not by name alone)."""
        ...

    def count(self, path: Any, recordings: set[int] | None = None, **opts: Any) -> int:
        """How many recordings `read` yields (cheaply where the format allows). `path` is a Path (a list
        of parts only for sources that read split inputs, as ROS bags)."""
        ...

    def read(self, path: Any, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        """The recordings at `path`, validated, one at a time.

        Raises:
            SourceError: naming the file, line or field that is wrong.
        """
        ...


class Opened:
    """The recordings at a path: `len()` is known before any is read; iterate to read them one by one."""

    def __init__(self, source: str, count: int, recordings: Iterator[Recording]):
        self.source = source
        self._count = count
        self._it = recordings

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[Recording]:
        return self._it


_SOURCES: list[Source] = []


def register_source(source: Source, before: str | None = None) -> None:
    """Add `source`; it is asked after the registered ones, or just before the one named `before`.

    Raises:
        SourceError: a source of that name is registered already.
    """
    if any(s.name == source.name for s in _SOURCES):
        raise SourceError(f"a source named {source.name!r} is registered already")
    names = [s.name for s in _SOURCES]
    _SOURCES.insert(names.index(before) if before in names else len(_SOURCES), source)


def unregister_source(name: str) -> None:
    _SOURCES[:] = [s for s in _SOURCES if s.name != name]


def source_names() -> tuple[str, ...]:
    return tuple(s.name for s in _SOURCES)


def _exists(path: Path) -> bool:
    from samllm.converters.detect import highd_prefix_exists

    return path.exists() or highd_prefix_exists(path)


def detect(path: Path) -> str:
    """The name of the source that reads `path`.

    Raises:
        SourceNotFound: nothing at `path`.
        SourceError: no source recognises it (an unreadable MCAP says what is wrong with it).
    """
    path = Path(path)
    if not _exists(path):
        raise SourceNotFound("no such file or folder", path)
    for s in _SOURCES:
        if s.looks_like(path):
            return s.name
    if path.is_file() and path.suffix == ".mcap":
        from samllm.converters.detect import mcap_problem

        raise SourceError(f"not a readable MCAP file ({mcap_problem(path)})", path)
    raise SourceError(
        "not a recognised source: expected a highD folder/prefix (XX_tracks.csv ...), a ROS 1 .bag, "
        "a ROS 2 bag folder or .mcap, a converted samllm recording or a folder of them",
        path,
    )


def _source(name: str) -> Source:
    return next(s for s in _SOURCES if s.name == name)


def open_recordings(path: Path | Sequence[Path], recordings: set[int] | None = None, **opts: Any) -> Opened:
    """The recordings at `path` (any registered source), or several ROS bags read as one (split bags).

    Args:
        path: an input, or a sequence of ROS bag parts.
        recordings: for highD datasets, the recording numbers to keep.
        opts: source options (ROS bags: topic, exclude_topics, lanes, time_source, rate, ...).

    Raises:
        SourceError: see `detect`, and whatever the source finds wrong.
    """
    if not isinstance(path, str | Path):
        parts = [Path(p) for p in path]
        if len(parts) > 1:
            for p in parts:
                if detect(p) != "rosbag":
                    raise SourceError(
                        "several inputs are read as one recording only when all are ROS bags "
                        "(split bags); convert other sources one at a time",
                        p,
                    )
            src = _source("rosbag")
            return Opened("rosbag", src.count(parts, recordings, **opts), src.read(parts, recordings, **opts))
        path = parts[0]
    path = Path(path)
    name = detect(path)
    src = _source(name)
    return Opened(name, src.count(path, recordings, **opts), src.read(path, recordings, **opts))


def load_recording(path: Path, **opts: Any) -> Recording:
    """The one recording at `path`.

    Raises:
        SourceError: no recording there, or several (name one of them).
    """
    opened = open_recordings(path, **opts)
    if len(opened) != 1:
        raise SourceError(
            f"holds {len(opened)} recordings; name one of them (replay and load read one at a time, "
            "e.g. data/01 for a highD recording)",
            path,
        )
    return next(iter(opened))


class ConvertedSource:
    """A recording converted by samllm: a Parquet folder (recording.json + tables) or a samllm MCAP."""

    name = "converted"

    def looks_like(self, path: Path) -> bool:
        from samllm.converters.detect import is_samllm_mcap
        from samllm.store.parquet import looks_like_parquet_recording

        return looks_like_parquet_recording(path) or (path.is_file() and is_samllm_mcap(path))

    def count(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> int:
        return 1

    def read(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        from samllm.store.mcap_reader import read_mcap
        from samllm.store.parquet import read_parquet

        yield read_mcap(path) if path.is_file() else read_parquet(path)


class HighDSource:
    """highD (and the simulator's highD-layout output): a dataset folder, a recording prefix or file."""

    name = "highD"

    def looks_like(self, path: Path) -> bool:
        from samllm.converters import highd

        return highd.looks_like_highd(path)

    def count(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> int:
        from samllm.converters import highd

        return len(highd.find_recordings(path, recordings))

    def read(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        from samllm.converters import highd

        for files in highd.find_recordings(path, recordings):
            yield highd.read_recording(files)


class RosbagSource:
    """ROS 1 `.bag`, ROS 2 bag folder, `.db3` or `.mcap` (or several parts of one bag)."""

    name = "rosbag"

    def looks_like(self, path: Path) -> bool:
        try:
            from samllm.converters import rosbag
        except ImportError:  # rosbags not installed: bags are not recognised
            return False
        return rosbag.looks_like_rosbag(path)

    def _read(self, path: Path | Sequence[Path], **opts: Any) -> list[Recording]:
        from samllm.converters import rosbag

        result = rosbag.read_bag(path, **opts)
        return result if isinstance(result, list) else [result]

    def count(self, path: Path | Sequence[Path], recordings: set[int] | None = None, **opts: Any) -> int:
        # A bag's recordings are its object topics; counting them means reading the bag (cached for read).
        self._cache: tuple[Any, dict[str, Any], list[Recording]] | None = (
            path,
            opts,
            self._read(path, **opts),
        )
        return len(self._cache[2])

    def read(
        self, path: Path | Sequence[Path], recordings: set[int] | None = None, **opts: Any
    ) -> Iterator[Recording]:
        cached = getattr(self, "_cache", None)
        self._cache = None
        if cached is not None and cached[0] == path and cached[1] == opts:
            yield from cached[2]
        else:
            yield from self._read(path, **opts)


class FolderSource:
    """A folder of converted recordings, as `samllm convert` writes it: subfolders with recording.json, else
    samllm .mcap files, in name order."""

    name = "folder"

    def _entries(self, path: Path) -> list[Path]:
        from samllm.converters.detect import is_samllm_mcap
        from samllm.store.parquet import looks_like_parquet_recording

        if not path.is_dir() or looks_like_parquet_recording(path):
            return []
        entries = sorted(p for p in path.iterdir() if not p.name.startswith("."))
        subs = [p for p in entries if looks_like_parquet_recording(p)]
        return subs or [p for p in entries if p.is_file() and p.suffix == ".mcap" and is_samllm_mcap(p)]

    def looks_like(self, path: Path) -> bool:
        return bool(self._entries(path))

    def count(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> int:
        return len(self._entries(path))

    def read(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        converted = ConvertedSource()
        for entry in self._entries(path):
            yield from converted.read(entry)


for _s in (ConvertedSource(), HighDSource(), RosbagSource(), FolderSource()):
    register_source(_s)
