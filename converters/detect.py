"""Format-level helpers of source recognition (highD prefixes, MCAP problems, samllm MCAPs) and the
recording-list syntax; the dispatcher over sources is samllm.sources."""

from __future__ import annotations

from pathlib import Path

from samllm.converters.highd_layout import tracks_glob
from samllm.errors import SourceError


def highd_prefix_exists(path: Path) -> bool:
    """A highD prefix (`data/01`) names no file itself; its `01_tracks.csv` does."""
    return any(path.parent.glob(tracks_glob(path.name))) if path.parent.is_dir() else False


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


def is_samllm_mcap(path: Path) -> bool:
    """A `.mcap` file with a `samllm.recording` metadata record (a converted recording or a replay)."""
    if path.suffix != ".mcap":
        return False
    from samllm.store.channels import RECORDING_METADATA
    from samllm.store.mcap_reader import open_reader

    try:
        with open(path, "rb") as fh:
            return any(m.name == RECORDING_METADATA for m in open_reader(fh).iter_metadata())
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
            raise SourceError(
                f"bad recording list {text!r}: use numbers 0-{MAX_RECORDING_NUMBER} and ranges like 1-10,12"
            ) from None
    return out
