"""ROS 1 / ROS 2 bags as a source: a `.bag`, a ROS 2 bag folder, a `.db3` or a ROS `.mcap`, or several
parts of one bag read as one recording (split bags: `many_inputs`). A bag is one task (its recordings are
its object topics, known only by reading it); the options are read_bag's (samllm.converters.rosbag)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from samllm.source_api import SourceBase, SourceOption

if TYPE_CHECKING:
    from samllm.recording import Recording

BagPath = Path | Sequence[Path]

OPTIONS = (
    SourceOption(
        "topic",
        "--topic",
        "ROS bags: topic(s) to convert, names or glob patterns such as '/perception/*' (repeatable; "
        "default: every supported type).",
        multiple=True,
    ),
    SourceOption(
        "exclude_topics",
        "--exclude-topic",
        "ROS bags: topic(s) never read, names or glob patterns (repeatable), e.g. a second tracker "
        "or a /tf you do not trust.",
        multiple=True,
    ),
    SourceOption(
        "lanes",
        "--lanes",
        "ROS bags: road description (JSON/YAML) instead of lanes inferred from the tracks.",
        type="file",
    ),
    SourceOption(
        "time_source",
        "--time-source",
        "ROS bags: take time from message header stamps or from the bag's log time.",
        type="choice",
        choices=("header", "log"),
        default="header",
        show_default=True,
    ),
    SourceOption(
        "rate",
        "--rate",
        "ROS bags: resampling rate (Hz).",
        type="float",
        default=25.0,
        minimum=0,
        maximum=1000,
        min_open=True,
        show_default=True,
    ),
    SourceOption(
        "max_gap",
        "--max-gap",
        "ROS bags: a track with no state for longer than this (s) is split into two agents.",
        type="float",
        default=0.5,
        minimum=0,
        maximum=3600,
        min_open=True,
        show_default=True,
    ),
    SourceOption(
        "fixed_frames",
        "--fixed-frame",
        "ROS bags: frame id(s) taken as fixed (default map, world, odom, earth, utm); objects in other "
        "frames are moved with the ego odometry or /tf.",
        multiple=True,
    ),
    SourceOption(
        "tf_tolerance",
        "--tf-tolerance",
        "ROS bags: how far (s) a stamp may lie outside the transforms and still be moved.",
        type="float",
        default=0.2,
        minimum=0,
        maximum=60,
        show_default=True,
    ),
    SourceOption(
        "recording_id", "--recording-id", "ROS bags: id of the (first) recording (default: bag name)."
    ),
)


class RosbagSource(SourceBase):
    """ROS 1 `.bag`, ROS 2 bag folder, `.db3` or `.mcap` (or several parts of one bag)."""

    name = "rosbag"
    label = "ROS bags (a ROS 1 .bag, a ROS 2 bag folder, .db3 or .mcap)"
    order = 30
    options = OPTIONS
    many_inputs = True

    def looks_like(self, path: Path) -> bool:
        try:
            from samllm.converters import rosbag
        except ImportError:  # rosbags not installed: bags are not recognised
            return False
        return rosbag.looks_like_rosbag(path)

    def _read(self, path: BagPath, **opts: Any) -> list[Recording]:
        from samllm.converters import rosbag

        result = rosbag.read_bag(path, **opts)
        return result if isinstance(result, list) else [result]

    def count(self, path: BagPath, recordings: set[int] | None = None, **opts: Any) -> int:
        # A bag's recordings are its object topics; counting them means reading the bag (cached for read).
        self._cache: tuple[Any, dict[str, Any], list[Recording]] | None = (
            path,
            opts,
            self._read(path, **opts),
        )
        return len(self._cache[2])

    def read(self, path: BagPath, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        cached = getattr(self, "_cache", None)
        self._cache = None
        if cached is not None and cached[0] == path and cached[1] == opts:
            yield from cached[2]
        else:
            yield from self._read(path, **opts)
