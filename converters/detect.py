"""Recognise a source by its content and read its recordings: the one face every converter sits behind."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

from samllm.errors import SourceError, SourceNotFound
from samllm.recording import Recording


def detect(path: Path) -> str:
    """'highD', 'rosbag' or 'converted' for a path, by content and layout, not by name alone.

    Raises:
        SourceError: the path does not exist or is no known source.
    """
    path = Path(path)
    if not path.exists() and not highd_prefix_exists(path):
        raise SourceNotFound("no such file or folder", path)
    from samllm.converters import highd
    from samllm.store.parquet import looks_like_parquet_recording

    if looks_like_parquet_recording(path) or (path.is_file() and _is_samllm_mcap(path)):
        return "converted"
    if highd.looks_like_highd(path):
        return "highD"
    try:
        from samllm.converters import rosbag
    except ImportError:
        rosbag = None  # type: ignore[assignment]
    if rosbag is not None and rosbag.looks_like_rosbag(path):
        return "rosbag"
    if path.is_file() and path.suffix == ".mcap":
        raise SourceError(f"not a readable MCAP file ({mcap_problem(path)})", path)
    raise SourceError(
        "not a recognised source: expected a highD folder/prefix (XX_tracks.csv ...), a ROS 1 .bag, a ROS 2 bag "
        "folder or .mcap, or a converted samllm recording",
        path,
    )


def highd_prefix_exists(path: Path) -> bool:
    """A highD prefix (`data/01`) names no file itself; its `01_tracks.csv` does."""
    return any(path.parent.glob(f"{path.name}_tracks.csv*")) if path.parent.is_dir() else False


def mcap_problem(path: Path) -> str:
    """What is wrong with an MCAP file that cannot be read, in words ("truncated", "empty", "bad magic")."""
    try:
        data = path.read_bytes()[:8]
    except OSError as exc:
        return f"cannot read: {exc.strerror}"
    if not data:
        return "empty file"
    if data != b"\x89MCAP0\r\n":
        return "bad magic: it does not start like an MCAP file"
    from samllm.store.mcap_reader import open_reader

    try:
        with open(path, "rb") as fh:
            reader = open_reader(fh)
            for _ in reader.iter_messages():
                pass
    except Exception as exc:  # the mcap reader raises many types for damaged files
        return f"truncated or damaged: {type(exc).__name__}"
    return "no samllm recording or bag in it"


def _is_samllm_mcap(path: Path) -> bool:
    if path.suffix != ".mcap":
        return False
    from samllm.store.mcap_reader import open_reader

    try:
        with open(path, "rb") as fh:
            return any(m.name == "samllm.recording" for m in open_reader(fh).iter_metadata())
    except Exception:
        return False


#: Recording numbers are file prefixes (highD: two digits); a list never needs more.
MAX_RECORDING_NUMBER = 9999


def parse_recording_list(text: str | None) -> set[int] | None:
    """'1-10,12' -> {1..10, 12}; None -> None (all).

    Raises:
        SourceError: on a malformed list.
    """
    if text is None or not text.strip():
        return None
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-", 1))
            else:
                lo = hi = int(part)
            if not 0 <= lo <= hi <= MAX_RECORDING_NUMBER:
                raise ValueError
            out.update(range(lo, hi + 1))
        except ValueError:
            raise SourceError(f"bad recording list {text!r}: use numbers 0-{MAX_RECORDING_NUMBER} and ranges like "
                              "1-10,12") from None  # fmt: skip
    return out


def _several_bags(paths: Sequence[Path]) -> list[Path]:
    """Several inputs are parts of one ROS bag recording: every one must be a bag.

    Raises:
        SourceError: naming an input that is not a ROS bag.
    """
    out = [Path(p) for p in paths]
    for p in out:
        if detect(p) != "rosbag":
            raise SourceError("several inputs are read as one recording only when all are ROS bags (split "
                              "bags); convert other sources one at a time", p)  # fmt: skip
    return out


def count_recordings(path: Path | Sequence[Path], recordings: set[int] | None = None, **options) -> int:
    """How many recordings `iter_recordings` will yield (cheap: no data is parsed for highD)."""
    if not isinstance(path, str | Path):
        several = [Path(p) for p in path]
        if len(several) > 1:
            return len(list(iter_recordings(several, recordings, **options)))
        path = several[0]
    kind = detect(path)
    if kind == "highD":
        from samllm.converters import highd

        return len(highd.find_recordings(path, recordings))
    return 1 if kind == "converted" else len(list(iter_recordings(path, recordings, **options)))


def iter_recordings(path: Path | Sequence[Path], recordings: set[int] | None = None, **options) -> Iterator[Recording]:
    """Yield every recording at `path`, converted into the unified schema, one at a time (bounded memory).

    Args:
        path: source path (see `detect`), or several ROS bags read as one (split bags).
        recordings: for highD datasets, the recording numbers to keep.
        options: source-specific options (ROS: topic, exclude_topics, lanes, time_source, rate).
    """
    if not isinstance(path, str | Path):
        several = [Path(p) for p in path]
        if len(several) > 1:
            from samllm.converters import rosbag

            yield from rosbag.read_bag(_several_bags(several), **options)
            return
        path = several[0]
    kind = detect(path)
    if kind == "converted":
        from samllm.store import load_recording

        yield load_recording(path)
    elif kind == "highD":
        from samllm.converters import highd

        for files in highd.find_recordings(path, recordings):
            yield highd.read_recording(files)
    else:
        from samllm.converters import rosbag

        result = rosbag.read_bag(path, **options)
        yield from (result if isinstance(result, list) else [result])
