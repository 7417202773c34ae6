"""The highD file layout, spelled once: file names, column lists (in file order), types and units.

Shared by the reader (`samllm.converters.highd`), the simulator's writer (`samllm.simulate.highd_files`),
the synthetic generator (`samllm.synthetic`), the checker (`samllm.converters.highd_check`) and source
recognition (`samllm.converters.detect`). Conventions (see ../shared/reference/highd.md): image frame, y
down; `x, y` the upper-left corner of the box; `width` the length along x and `height` the width across (m);
velocities (m/s) and accelerations (m/s^2) signed in the image frame; frames start at 1.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path

import pyarrow as pa

F64, I32, I64, I16, I8 = pa.float64(), pa.int32(), pa.int64(), pa.int16(), pa.int8()

#: The three files of one recording `XX`: `XX_<kind>.csv`, optionally gzip-compressed (`.csv.gz`).
TRACKS = "tracks"
TRACKS_META = "tracksMeta"
RECORDING_META = "recordingMeta"
KINDS = (RECORDING_META, TRACKS_META, TRACKS)
SUFFIX = ".csv"
GZ_SUFFIX = ".csv.gz"
#: highD frames start at 1: t = 0 at frame 1.
FIRST_FRAME = 1
#: recordingMeta `speedLimit` of a road without a limit.
NO_SPEED_LIMIT = -1.0
#: Separator of the marking positions in `upperLaneMarkings` / `lowerLaneMarkings` (image y, m).
MARKING_SEPARATOR = ";"

#: `XX_tracks.csv[.gz]`: the file that marks a recording (group 1: the recording number).
TRACKS_FILE_RE = re.compile(rf"^(\d+)_{TRACKS}\.csv(\.gz)?$")
#: Any of the three files, or a bare prefix `XX` (group 1: the recording number).
ANY_FILE_RE = re.compile(rf"^(\d+)(_{TRACKS}|_{TRACKS_META}|_{RECORDING_META})?(\.csv|\.csv\.gz)?$")


def file_name(recording_id: str, kind: str, compressed: bool = False) -> str:
    """`XX_<kind>.csv` (or `.csv.gz`) of recording `recording_id` (the two-digit prefix, e.g. "01")."""
    return f"{recording_id}_{kind}{GZ_SUFFIX if compressed else SUFFIX}"


def file_path(prefix: Path, kind: str) -> Path:
    """`XX_<kind>.csv` beside `prefix` (`.../XX`), or `XX_<kind>.csv.gz` when only the compressed one
    exists."""
    plain = prefix.parent / file_name(prefix.name, kind)
    gz = prefix.parent / file_name(prefix.name, kind, compressed=True)
    return gz if gz.is_file() and not plain.is_file() else plain


def tracks_glob(prefix_name: str) -> str:
    """Glob of a prefix's tracks file, plain or compressed (`01_tracks.csv*`)."""
    return f"{prefix_name}_{TRACKS}{SUFFIX}*"


#: Neighbour ids of tracks.csv (0 = none) and their unified-schema names.
NEIGHBOUR_COLUMNS = {
    "precedingId": "preceding_id",
    "followingId": "following_id",
    "leftPrecedingId": "left_preceding_id",
    "leftAlongsideId": "left_alongside_id",
    "leftFollowingId": "left_following_id",
    "rightPrecedingId": "right_preceding_id",
    "rightAlongsideId": "right_alongside_id",
    "rightFollowingId": "right_following_id",
}

#: XX_tracks.csv, in file order: frame, id, box (m), velocity (m/s), acceleration (m/s^2), sight
#: distances (m), headways dhw (m), thw and ttc (s; 0 = no preceding vehicle), neighbours, laneId.
TRACKS_COLUMNS: dict[str, pa.DataType] = {
    "frame": I32,
    "id": I64,
    "x": F64,
    "y": F64,
    "width": F64,
    "height": F64,
    "xVelocity": F64,
    "yVelocity": F64,
    "xAcceleration": F64,
    "yAcceleration": F64,
    "frontSightDistance": F64,
    "backSightDistance": F64,
    "dhw": F64,
    "thw": F64,
    "ttc": F64,
    "precedingXVelocity": F64,
    **dict.fromkeys(NEIGHBOUR_COLUMNS, I64),
    "laneId": I16,
}
#: Columns of tracks.csv the reader requires; the others (from frontSightDistance on) may be absent.
TRACKS_REQUIRED = tuple(TRACKS_COLUMNS)[:10]  # frame .. yAcceleration
TRACKS_OPTIONAL = frozenset(TRACKS_COLUMNS) - frozenset(TRACKS_REQUIRED)

#: XX_tracksMeta.csv, in file order (one row per vehicle; minDHW/minTHW/minTTC -1 = never a leader).
TRACKS_META_COLUMNS: dict[str, pa.DataType] = {
    "id": I64,
    "width": F64,
    "height": F64,
    "initialFrame": I32,
    "finalFrame": I32,
    "numFrames": I32,
    "class": pa.string(),
    "drivingDirection": I8,
    "traveledDistance": F64,
    "minXVelocity": F64,
    "maxXVelocity": F64,
    "meanXVelocity": F64,
    "minDHW": F64,
    "minTHW": F64,
    "minTTC": F64,
    "numLaneChanges": I16,
}
#: The tracksMeta columns the converter reads (numLaneChanges may be absent): the rest it ignores.
TRACKS_META_READ: dict[str, pa.DataType] = {
    k: TRACKS_META_COLUMNS[k]
    for k in (
        "id",
        "width",
        "height",
        "initialFrame",
        "finalFrame",
        "numFrames",
        "class",
        "drivingDirection",
        "numLaneChanges",
    )
}
TRACKS_META_OPTIONAL = frozenset({"numLaneChanges"})

#: XX_recordingMeta.csv, in file order (one row): numbers as the reader parses them (int or float;
#: frameRate Hz, speedLimit m/s, duration s, totalDrivenDistance m, totalDrivenTime s), str for text.
RECORDING_META_COLUMNS: dict[str, type] = {
    "id": int,
    "frameRate": float,
    "locationId": int,
    "speedLimit": float,
    "month": str,
    "weekDay": str,
    "startTime": str,
    "duration": float,
    "totalDrivenDistance": float,
    "totalDrivenTime": float,
    "numVehicles": int,
    "numCars": int,
    "numTrucks": int,
    "upperLaneMarkings": str,
    "lowerLaneMarkings": str,
}
#: The two marking fields: direction 1 drives on the upper carriageway, direction 2 on the lower.
MARKINGS = {1: "upperLaneMarkings", 2: "lowerLaneMarkings"}
RECORDING_META_REQUIRED = ("id", "frameRate", *MARKINGS.values())
#: Numeric fields the reader parses and checks (the driven totals are not read).
RECORDING_META_NUMERIC = {
    k: t
    for k, t in RECORDING_META_COLUMNS.items()
    if t is not str and k not in ("totalDrivenDistance", "totalDrivenTime")
}
#: Text fields kept when not empty.
RECORDING_META_TEXT = ("month", "weekDay", "startTime")

#: tracksMeta `class` values as highD writes them, and the unified class each names (case-insensitive).
CAR, TRUCK = "Car", "Truck"
CLASSES = {
    "car": "car",
    "truck": "truck",
    "bus": "bus",
    "van": "van",
    "motorcycle": "motorcycle",
    "motorbike": "motorcycle",
    "bicycle": "bicycle",
    "pedestrian": "pedestrian",
}
#: recordingMeta's per-class vehicle counts and the class they count.
CLASS_COUNTS = {"numCars": "car", "numTrucks": "truck"}


def header(columns: Iterable[str]) -> str:
    """The CSV header line (no line end) of a column list (a dict gives its keys, in order)."""
    return ",".join(columns)
