"""Opening a bag: its topics (type, embedded definition, count) and a stream of raw messages.

ROS 1 `.bag` files and ROS 2 bags (folders with metadata.yaml, sqlite3 or mcap storage, bare `.db3`, bare
`.mcap` with the ros2 profile) are read with rosbags' readers, one reader per bag (not AnyReader, so that
definitions are parsed per topic). An `.mcap` file with ROS 1 channels (profile "ros1", ros1msg schemas),
which rosbags does not read, is read with the `mcap` package, CRCs checked. Reader errors become
`SourceError`s that name the file and, for the usual causes, say what to do.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from samllm.converters.rosbag.detect import MCAP_MAGIC, ROS1_MAGIC, mcap_profile
from samllm.errors import SourceError, SourceNotFound


@dataclass
class Topic:
    """One topic of a bag.

    Attributes:
        name: topic name.
        msgtype: normalised type name, "pkg/msg/Type".
        fmt: format of the embedded definition: "msg", "idl" or "" (none embedded).
        definition: the embedded definition text ("" when none).
        digest: the bag's type hash (ROS 1 md5, ROS 2 RIHS01), "" when unknown.
        count: number of messages.
    """

    name: str
    msgtype: str
    fmt: str
    definition: str
    digest: str
    count: int
    handles: list[Any] = field(default_factory=list, repr=False)


class BagSource:
    """An open bag (context manager).

    Attributes:
        path: the bag.
        kind: "rosbag1" (ROS 1 serialization) or "rosbag2" (CDR).
        distro: the ROS 2 distro the bag names, or None.
        topics: topic name -> Topic.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.kind = "rosbag2"
        self.distro: str | None = None
        self.topics: dict[str, Topic] = {}
        self._reader: Any = None
        self._mcap: Any = None
        self._fh: Any = None

    @property
    def ros1(self) -> bool:
        return self.kind == "rosbag1"

    def __enter__(self) -> BagSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        """Open the bag and list its topics.

        Raises:
            SourceError: not a bag, truncated, unindexed, unsupported storage.
        """
        p = self.path
        if not p.exists():
            raise SourceNotFound("no such file or folder", p)
        head = b""
        if p.is_file():
            with open(p, "rb") as fh:
                head = fh.read(16)
        if head.startswith(ROS1_MAGIC):
            self.kind = "rosbag1"
            self._open_rosbags(p, ros1=True)
        elif head.startswith(MCAP_MAGIC) and mcap_profile(p) != "ros2":
            self._open_mcap(p)
        else:
            self._open_rosbags(p, ros1=False)

    def _open_rosbags(self, p: Path, ros1: bool) -> None:
        from rosbags.interfaces import MessageDefinitionFormat
        from rosbags.rosbag1 import Reader as Reader1
        from rosbags.rosbag2 import Reader as Reader2

        fmts = {MessageDefinitionFormat.MSG: "msg", MessageDefinitionFormat.IDL: "idl"}
        try:
            reader = Reader1(p) if ros1 else Reader2(p)
            reader.open()
        except FileNotFoundError as exc:
            raise SourceError(f"not a ROS bag: {exc}", p) from None
        except Exception as exc:  # rosbags' ReaderError, sqlite3 errors, struct errors on damaged files
            raise SourceError(_explain_open_error(exc, ros1), p) from None
        self._reader = reader
        if not ros1:
            meta = getattr(getattr(reader, "storage", None), "metadata", None)
            self.distro = getattr(meta, "ros_distro", None)
        for conn in reader.connections:
            t = self.topics.get(conn.topic)
            fmt = fmts.get(conn.msgdef.format, "")
            if t is None:
                t = self.topics[conn.topic] = Topic(
                    conn.topic, conn.msgtype, fmt, conn.msgdef.data if fmt else "", conn.digest or "", 0
                )
            elif t.msgtype != conn.msgtype:
                # One topic, two types: keep the first; the others cannot be converted with it.
                continue
            t.count += max(conn.msgcount, 0)
            t.handles.append(conn)

    def _open_mcap(self, p: Path) -> None:
        from samllm.store.mcap_reader import open_reader

        self._fh = open(p, "rb")  # noqa: SIM115 (closed in close())
        try:
            self._mcap = open_reader(self._fh)
            summary = self._mcap.get_summary()
        except Exception as exc:
            self.close()
            raise SourceError(
                f"cannot read this MCAP file ({exc}); it looks truncated or damaged", p
            ) from None
        if summary is None:
            self.close()
            raise SourceError("this MCAP file has no summary section (it looks truncated)", p)
        encodings = {s.encoding for s in summary.schemas.values()}
        ros1 = "ros1msg" in encodings
        self.kind = "rosbag1" if ros1 else "rosbag2"
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            if schema is None or schema.encoding not in ("ros1msg", "ros2msg", "ros2idl"):
                continue
            name = schema.name if "/msg/" in schema.name else schema.name.replace("/", "/msg/", 1)
            fmt = "idl" if schema.encoding == "ros2idl" else "msg"
            t = self.topics.get(ch.topic)
            if t is None:
                t = self.topics[ch.topic] = Topic(
                    ch.topic, name, fmt, schema.data.decode("utf-8", "replace"), "", 0
                )
            t.count += counts.get(cid, 0)
            t.handles.append(cid)

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None
        if self._fh is not None:
            self._fh.close()
            self._fh = None
            self._mcap = None

    def messages(self, topics: list[str]) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time (ns), serialized message) of the given topics, in log-time order.

        Raises:
            SourceError: the data section is damaged (truncated chunk, bad CRC).
        """
        try:
            if self._mcap is not None:
                for _schema, channel, message in self._mcap.iter_messages(topics=topics):
                    yield channel.topic, message.log_time, message.data
                return
            conns = [c for name in topics for c in self.topics[name].handles]
            wanted = set(topics)
            for conn, stamp, raw in self._reader.messages(connections=conns):
                if conn.topic in wanted:
                    yield conn.topic, stamp, raw
        except SourceError:
            raise
        except Exception as exc:
            raise SourceError(
                f"reading messages failed ({type(exc).__name__}: {exc}); the bag looks truncated or damaged",
                self.path,
            ) from None


def _explain_open_error(exc: Exception, ros1: bool) -> str:
    text = str(exc) or type(exc).__name__
    low = text.lower()
    if "not indexed" in low or "index looks damaged" in low:
        return (
            f"cannot open ROS 1 bag: {text} The bag has no valid index, as happens when a recording is cut "
            f"off; `rosbag reindex` it (ROS 1) and convert again"
        )
    if "end magic" in low or "footer" in low or "summary" in low:
        return (
            f"cannot open MCAP file: {text} The file is truncated (no footer); recover it with `mcap recover`"
        )
    if isinstance(exc, sqlite3.DatabaseError) or "database" in low or "malformed" in low:
        return f"cannot open the ROS 2 sqlite3 storage: {text} (truncated or damaged .db3 file)"
    kind = "ROS 1 bag" if ros1 else "ROS 2 bag"
    return f"cannot open {kind}: {text}"


class MultiBagSource:
    """Several bags read as one (split ROS 2 bags `drive_0.db3 drive_1.db3`, consecutive ROS 1 bags), as
    rosbags' AnyReader takes several paths: topics merged by name, messages merged in log-time order.

    Same face as `BagSource` (path: the first bag; kind, distro, topics, ros1, messages). Every bag must be
    of the same kind (ROS 1 or ROS 2 serialization), and a topic must have one type in every bag.
    """

    def __init__(self, paths: list[Path]):
        self.paths = [Path(p) for p in paths]
        self.path = self.paths[0]
        self.kind = "rosbag2"
        self.distro: str | None = None
        self.topics: dict[str, Topic] = {}
        self._sources: list[BagSource] = []

    @property
    def ros1(self) -> bool:
        return self.kind == "rosbag1"

    def __enter__(self) -> MultiBagSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        """Open every bag and merge their topic lists.

        Raises:
            SourceError: a bag does not open, the bags mix ROS 1 and ROS 2, or a topic changes type.
        """
        try:
            for p in self.paths:
                src = BagSource(p)
                src.open()
                self._sources.append(src)
            first = self._sources[0]
            self.kind, self.distro = first.kind, first.distro
            for src in self._sources:
                if src.kind != first.kind:
                    raise SourceError(
                        f"is a {src.kind} bag but {first.path} is {first.kind}; bags read as one "
                        "recording must be of one kind",
                        src.path,
                    )
                for name, t in src.topics.items():
                    have = self.topics.get(name)
                    if have is None:
                        self.topics[name] = Topic(t.name, t.msgtype, t.fmt, t.definition, t.digest, t.count)
                    elif have.msgtype != t.msgtype:
                        raise SourceError(
                            f"topic {name} has type {t.msgtype} here but {have.msgtype} in "
                            f"{self._owner(name)}; bags read as one recording must agree",
                            src.path,
                        )
                    else:
                        have.count += t.count
        except BaseException:
            self.close()
            raise

    def _owner(self, name: str) -> Path:
        return next(s.path for s in self._sources if name in s.topics)

    def close(self) -> None:
        for src in self._sources:
            src.close()
        self._sources = []

    def messages(self, topics: list[str]) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time (ns), serialized message) of the given topics over every bag, in log-time order
        (bags that overlap in time interleave; equal times keep the order the bags were given in)."""
        import heapq

        streams = []
        for src in self._sources:
            mine = [t for t in topics if t in src.topics]
            if mine:
                streams.append(src.messages(mine))
        yield from heapq.merge(*streams, key=lambda m: m[1])


def open_bags(paths: Path | list[Path]) -> BagSource | MultiBagSource:
    """A BagSource for one bag, a MultiBagSource for several (not yet opened)."""
    if isinstance(paths, list | tuple):
        if len(paths) == 1:
            return BagSource(Path(paths[0]))
        return MultiBagSource([Path(p) for p in paths])
    return BagSource(Path(paths))
