"""Recognising ROS bags by content, not by name.

A ROS 1 bag starts with `#ROSBAG V2.0`; a ROS 2 bag is a folder whose metadata.yaml holds
`rosbag2_bagfile_information`, or a bare sqlite3 storage file with rosbag2's `topics` and `messages` tables,
or an MCAP file whose profile is "ros1"/"ros2" or whose schemas are ros1msg/ros2msg/ros2idl (samllm's own
MCAP output, JSON channels, is not a bag).
"""

from __future__ import annotations

import sqlite3
import struct
from pathlib import Path

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
ROS_SCHEMA_ENCODINGS = {"ros1msg", "ros2msg", "ros2idl"}


def looks_like_rosbag(path: str | Path) -> bool:
    """True when `path` is a ROS 1 bag, a ROS 2 bag folder or storage file, or an MCAP file of ROS messages.

    Never raises for unreadable or odd paths; it answers False.
    """
    p = Path(path)
    try:
        if p.is_dir():
            meta = p / "metadata.yaml"
            return meta.is_file() and "rosbag2_bagfile_information" in meta.read_text(
                encoding="utf-8", errors="replace"
            )
        if not p.is_file():
            return False
        with open(p, "rb") as fh:
            head = fh.read(16)
        if head.startswith(ROS1_MAGIC):
            return True
        if head.startswith(MCAP_MAGIC):
            if mcap_profile(p) in ("ros1", "ros2"):
                return True
            return bool(_mcap_schema_encodings(p) & ROS_SCHEMA_ENCODINGS)
        if head.startswith(SQLITE_MAGIC):
            return _is_rosbag2_sqlite(p)
    except OSError:
        return False
    return False


def mcap_profile(path: Path) -> str | None:
    """The profile string of an MCAP file's header record, None when it cannot be read."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(8 + 1 + 8 + 4 + 256)
        if not data.startswith(MCAP_MAGIC) or data[8] != 0x01:
            return None
        (n,) = struct.unpack_from("<I", data, 17)
        return data[21 : 21 + n].decode("utf-8", "replace")
    except (OSError, struct.error, IndexError):
        return None


def _mcap_schema_encodings(path: Path) -> set[str]:
    try:
        from samllm.store.mcap_reader import open_reader

        with open(path, "rb") as fh:
            summary = open_reader(fh).get_summary()
        return {s.encoding for s in summary.schemas.values()} if summary else set()
    except Exception:  # a damaged MCAP file is not recognised as a bag by its schemas
        return set()


def _is_rosbag2_sqlite(path: Path) -> bool:
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            names = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        finally:
            con.close()
    except sqlite3.Error:
        return False
    return {"topics", "messages"} <= names
