"""highD CSV recordings -> unified Recording.

Conventions (see shared notes and schemas/unified.json): highD's x, y are the upper-left corner of the box in
an image frame with y pointing down; `width` is the length along x and `height` the width across. The map
frame keeps x and flips y: x = x_csv + width/2, y = -(y_csv + height/2), vy = -yVelocity, ay = -yAcceleration.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from samllm import schema
from samllm.converters import highd_layout as layout
from samllm.converters.build import Agents, Column, States, build_recording, straight_road
from samllm.converters.csv_table import open_binary, read_typed_csv
from samllm.errors import SourceError, SourceNotFound
from samllm.recording import Recording

SOURCE = "highD"
F64, I32, I64, I16 = pa.float64(), pa.int32(), pa.int64(), pa.int16()

# The file layout lives in highd_layout; these names are kept for callers of this module.
TRACKS_COLUMNS = layout.TRACKS_COLUMNS
TRACKS_OPTIONAL = layout.TRACKS_OPTIONAL
TRACKS_META_COLUMNS = layout.TRACKS_META_READ
RECORDING_META_REQUIRED = layout.RECORDING_META_REQUIRED
NEIGHBOUR_COLUMNS = layout.NEIGHBOUR_COLUMNS
CLASSES = layout.CLASSES


@dataclass(frozen=True)
class HighDFiles:
    """The three CSV files of one highD recording."""

    recording_id: str
    tracks: Path
    tracks_meta: Path
    recording_meta: Path


def find_recordings(path: Path, recordings: set[int] | None = None) -> list[HighDFiles]:
    """highD recordings at `path`: a dataset folder, a recording's file prefix (`data/01`) or one of its
    files.

    Args:
        path: folder holding `XX_tracks.csv` files, a prefix `.../XX`, or a file `.../XX_tracks.csv`.
        recordings: keep only these recording numbers (None keeps all).

    Raises:
        SourceError: nothing highD-like found, or a requested recording missing.
    """
    path = Path(path)
    if path.is_dir():
        prefixes = sorted(
            {
                (p.parent / m.group(1))
                for p in path.iterdir()
                if (m := layout.TRACKS_FILE_RE.match(p.name)) and p.is_file()
            }
        )
        if not prefixes:
            raise SourceError("no highD recording (XX_tracks.csv) in this folder", path)
    else:
        m = layout.ANY_FILE_RE.match(path.name)
        if not m:
            raise SourceError(
                "not a highD recording: expected a folder, a prefix like 01, or 01_tracks.csv", path
            )
        prefixes = [path.parent / m.group(1)]
    found = [
        HighDFiles(
            recording_id=p.name,
            tracks=layout.file_path(p, layout.TRACKS),
            tracks_meta=layout.file_path(p, layout.TRACKS_META),
            recording_meta=layout.file_path(p, layout.RECORDING_META),
        )
        for p in prefixes
    ]
    if recordings is not None:
        have = {int(f.recording_id) for f in found}
        missing = sorted(recordings - have)
        if missing:
            raise SourceError(f"recording(s) {', '.join(map(str, missing))} not found", path)
        found = [f for f in found if int(f.recording_id) in recordings]
    return found


def looks_like_highd(path: Path) -> bool:
    """True when `path` names a highD folder, prefix or file (no content is parsed)."""
    try:
        find_recordings(path)
    except SourceError:
        return False
    return True


def read_recording(files: HighDFiles) -> Recording:
    """Read and validate one highD recording, returning it in the unified schema.

    Raises:
        SourceError: naming the file, line and column of the first problem found.
    """
    rid = files.recording_id
    meta = _read_recording_meta(files.recording_meta)
    if rid.isdigit() and "id" in meta and int(meta["id"]) != int(rid):
        raise SourceError(
            f"id is {meta['id']} but the files are named {rid}_*: which recording is this?",
            files.recording_meta,
            line=2,
            column="id",
        )
    tmeta = read_typed_csv(files.tracks_meta, TRACKS_META_COLUMNS, optional=layout.TRACKS_META_OPTIONAL)
    raw = read_typed_csv(files.tracks, TRACKS_COLUMNS, optional=TRACKS_OPTIONAL)

    _check_finite(raw, files.tracks)
    frame = raw.column("frame").to_numpy()
    ids = raw.column("id").to_numpy()
    _check_ids_and_frames(ids, frame, files.tracks, "frame")
    tm_id, tm_first = tmeta.column("id").to_numpy(), tmeta.column("initialFrame").to_numpy()
    _check_ids_and_frames(tm_id, tm_first, files.tracks_meta, "initialFrame")
    order_id = np.lexsort((frame, ids))
    _check_contiguous(ids, frame, order_id, files.tracks)
    agents_info = _check_tracks_meta(tmeta, raw, ids, frame, order_id, files)
    _check_recording_meta(meta, tmeta, files.recording_meta)
    _check_carriageways(meta, tmeta, files)

    states = _map_states(raw, ids, frame, agents_info)
    upper, lower = (meta[name] for name in layout.MARKINGS.values())
    x_lo = float(np.floor(np.min(raw.column("x").to_numpy())))
    x_hi = float(np.ceil(np.max(states.x + raw.column("width").to_numpy() / 2.0)))
    # Marking y's are image y (down): negated into the map frame; direction 1 travels towards -x.
    lanes = straight_road(rid, [(1, -1, [-v for v in upper]), (2, +1, [-v for v in lower])], (x_lo, x_hi))
    return build_recording(
        rid,
        states,
        _agents(agents_info),
        lanes,
        source=SOURCE,
        source_path=str(files.tracks.parent),
        frame_rate=meta["frameRate"],
        first_frame=layout.FIRST_FRAME,
        lanes_inferred=False,
        meta=_recording_fields(meta),
        columns=_source_columns(raw),
        where=str(files.tracks.parent),
        tracks_where=str(files.tracks),
        agents_where=str(files.tracks_meta),
    )


def _agents(info: dict) -> Agents:
    """The agents as tracksMeta describes them (checked against tracks by _check_tracks_meta)."""
    return Agents(
        agent_id=info["ids"],
        cls=info["class"],
        length=info["length"],
        width=info["width"],
        driving_direction=info["direction"],
        first_frame=info["first"],
        last_frame=info["last"],
    )


def _recording_fields(meta: dict) -> dict:
    """The recordings-row fields only highD has, from recordingMeta (speedLimit -1: no limit, null)."""
    speed_limit = meta.get("speedLimit")
    return {
        "speed_limit": None if speed_limit is None or speed_limit < 0 else float(speed_limit),
        "location_id": meta.get("locationId"),
        "month": meta.get("month"),
        "weekday": meta.get("weekDay"),
        "start_time": meta.get("startTime"),
    }


def _map_states(raw: pa.Table, ids: np.ndarray, frame: np.ndarray, agents_info: dict) -> States:
    """highD's image-frame rows in the map frame (x kept, y flipped, box corner -> centre), vectorised."""
    xc = raw.column("x").to_numpy() + raw.column("width").to_numpy() / 2.0
    yc = 0.0 - (raw.column("y").to_numpy() + raw.column("height").to_numpy() / 2.0)
    vx = raw.column("xVelocity").to_numpy()
    vy = 0.0 - raw.column("yVelocity").to_numpy()  # 0.0 - v keeps +0.0 (no -0.0 in output)
    ax = raw.column("xAcceleration").to_numpy()
    ay = 0.0 - raw.column("yAcceleration").to_numpy()
    row_dir = agents_info["direction"][np.searchsorted(agents_info["ids"], ids)]
    travel = np.where(row_dir == 1, -1.0, 1.0)
    speed = np.hypot(vx, vy)
    heading = np.where(speed >= 0.5, np.arctan2(vy, vx), np.where(travel > 0, 0.0, np.pi))
    return States(
        frame=frame,
        agent_id=ids,
        x=xc,
        y=yc,
        vx=vx,
        vy=vy,
        ax=ax,
        ay=ay,
        heading=heading,
        length=raw.column("width").to_numpy(),
        width=raw.column("height").to_numpy(),
        carriageway=row_dir,
    )


#: highD's headway columns and their unified names; highD writes 0 when there is no preceding vehicle.
_HEADWAYS = {"dhw": "dhw", "thw": "thw", "ttc": "ttc", "precedingXVelocity": "preceding_vx"}
_SIGHT = {"frontSightDistance": "front_sight_distance", "backSightDistance": "back_sight_distance"}


def _source_columns(raw: pa.Table) -> dict[str, Column]:
    """The optional tracks columns the file has, as unified columns (0 = none stored as null)."""
    names = set(raw.column_names)

    def src(name: str) -> np.ndarray:
        return raw.column(name).to_numpy()

    cols: dict[str, Column] = {}
    if "laneId" in names:
        cols["src_lane_id"] = (src("laneId"), I16, None)
    # highD writes 0 for headways (and -1 in tracksMeta) when there is no preceding vehicle: store null.
    no_leader = src("precedingId") == 0 if "precedingId" in names else None
    for name, dst in _HEADWAYS.items():
        if name in names:
            v = src(name)
            cols[dst] = (v, F64, no_leader if no_leader is not None else v == 0)
    for name, dst in _SIGHT.items():
        if name in names:
            cols[dst] = (src(name), F64, None)
    for name, dst in NEIGHBOUR_COLUMNS.items():
        if name in names:
            v = src(name)
            cols[dst] = (v, I64, v == 0)
    return cols


#: A real recordingMeta file is ~300 bytes.
MAX_RECORDING_META_BYTES = 1 << 20


def _read_recording_meta(path: Path) -> dict:
    """The one row of a recordingMeta file: numbers parsed and checked, text fields, markings as lists.

    Raises:
        SourceNotFound, SourceError: naming the file, and the line and column where there is one.
    """
    header, row = _recording_meta_row(path)
    values = dict(zip(header, (c.strip() for c in row), strict=True))
    out: dict = {}
    for name, kind in layout.RECORDING_META_NUMERIC.items():
        if name not in values:
            continue
        text = values[name][:40]
        try:
            v = float(values[name])
        except ValueError:
            raise SourceError(f"{text!r} is not a number", path, line=2, column=name) from None
        if not np.isfinite(v):
            raise SourceError(f"{text!r} is not a finite number", path, line=2, column=name)
        if kind is int:
            if v != np.floor(v) or abs(v) >= 2**53:
                raise SourceError(
                    f"{text!r} is not an integer of a plausible size", path, line=2, column=name
                )
            v = int(v)
        out[name] = v
    problem = schema.frame_rate_problem(out["frameRate"])
    if problem:
        raise SourceError(problem, path, line=2, column="frameRate")
    for name in layout.RECORDING_META_TEXT:
        if values.get(name):
            out[name] = values[name]
    for name in layout.MARKINGS.values():
        out[name] = _parse_markings(values[name], path, name)
    # A one-direction camera (or a ROS recording written as highD) has one carriageway: the other's
    # markings are empty. At least one carriageway must have lanes.
    upper, lower = layout.MARKINGS[1], layout.MARKINGS[2]
    if not out[upper] and not out[lower]:
        raise SourceError(f"no lane markings: {upper} and {lower} are both empty", path, line=2, column=upper)
    return out


def _recording_meta_row(path: Path) -> tuple[list[str], list[str]]:
    """(header, the one data row) of a recordingMeta file, read as bounded UTF-8 CSV text."""
    if not path.is_file():
        raise SourceNotFound("file not found", path)
    try:
        with open_binary(path) as fh:
            data = fh.read(MAX_RECORDING_META_BYTES + 1)
        if len(data) > MAX_RECORDING_META_BYTES:
            raise SourceError(
                f"larger than {MAX_RECORDING_META_BYTES} bytes: not a recordingMeta file (one header, "
                "one row of ~300 bytes)",
                path,
            )
        if b"\x00" in data:
            raise SourceError("holds a NUL byte (a binary file?)", path)
        rows = list(csv.reader(io.StringIO(data.decode("utf-8-sig"), newline="")))
    except UnicodeDecodeError as exc:
        raise SourceError(f"not UTF-8 text (byte {exc.start})", path) from None
    except csv.Error as exc:
        raise SourceError(f"not a valid CSV file: {exc}", path) from None
    except (OSError, EOFError) as exc:
        raise SourceError(f"cannot read: {exc}", path) from None
    if not rows or not any(c.strip() for c in rows[0]):
        raise SourceError("file is empty", path)
    header = [h.strip() for h in rows[0]]
    missing = [c for c in RECORDING_META_REQUIRED if c not in header]
    if missing:
        raise SourceError(f"missing column(s) {', '.join(missing)}", path, line=1)
    data_rows = [r for r in rows[1:] if any(c.strip() for c in r)]
    if len(data_rows) != 1:
        raise SourceError(f"expected exactly one data row, found {len(data_rows)}", path)
    row = data_rows[0]
    if len(row) != len(header):
        raise SourceError(f"line has {len(row)} fields, the header has {len(header)}", path, line=2)
    return header, row


def _parse_markings(text: str, path: Path, column: str) -> list[float]:
    """';'-separated marking positions (image y, m), or [] for an empty field (no carriageway there)."""
    if not text.strip():
        return []
    parts = [p.strip() for p in text.split(layout.MARKING_SEPARATOR)]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise SourceError(
            f"lane markings must be ';'-separated numbers in metres, got {text!r}",
            path,
            line=2,
            column=column,
        ) from None
    if len(vals) < 2:
        raise SourceError(f"need at least two lane markings, got {text!r}", path, line=2, column=column)
    if not all(np.isfinite(vals)) or not all(b > a for a, b in zip(vals, vals[1:], strict=False)):
        raise SourceError(
            f"lane markings must be finite and strictly increasing, got {text!r}", path, line=2, column=column
        )
    return vals


#: Plausibility bounds of highD columns (m, m/s, m/s^2): beyond them a value is garbage, not traffic.
BOUNDS = {
    "x": 1e6,
    "y": 1e6,
    "width": 100.0,
    "height": 20.0,
    "xVelocity": 150.0,
    "yVelocity": 150.0,
    "xAcceleration": 100.0,
    "yAcceleration": 100.0,
}


#: highD vehicle ids count from 1 (0 means "no vehicle" in the neighbour columns); frames count from 1.
MAX_ID = 2**31 - 1
MAX_FRAME = 2**31 - 1


def _check_ids_and_frames(ids: np.ndarray, frame: np.ndarray, path: Path, frame_column: str) -> None:
    """Vehicle ids in [1, MAX_ID] (id 0 would turn every neighbour reference to it into "none") and frames in
    [1, MAX_FRAME] (negative frames would give negative MCAP times)."""
    for values, name, col, hi in (
        (ids, "vehicle id", "id", MAX_ID),
        (frame, "frame", frame_column, MAX_FRAME),
    ):
        bad = (values < 1) | (values > hi)
        if bad.any():
            row = int(np.argmax(bad))
            why = " (0 means 'no vehicle' in highD's neighbour columns)" if name == "vehicle id" else ""
            raise SourceError(f"{name} {values[row]} is outside 1..{hi}{why}", path, line=row + 2, column=col)


def _check_finite(raw: pa.Table, path: Path) -> None:
    for name in raw.column_names:
        col = raw.column(name)
        if not pa.types.is_floating(col.type):
            continue
        v = col.to_numpy()
        bad = ~np.isfinite(v)
        if name in BOUNDS:
            bad |= np.abs(np.nan_to_num(v)) > BOUNDS[name]
        if name in ("width", "height"):
            bad |= v <= 0
        if bad.any():
            row = int(np.argmax(bad))
            what = (
                "is not a finite number"
                if not np.isfinite(v[row])
                else ("must be positive" if v[row] <= 0 else f"is beyond {BOUNDS[name]:g} (not plausible)")
            )
            raise SourceError(f"value {v[row]} {what}", path, line=row + 2, column=name)


def _check_contiguous(ids: np.ndarray, frame: np.ndarray, order: np.ndarray, path: Path) -> None:
    i, f = ids[order], frame[order]
    same = i[1:] == i[:-1]
    step = f[1:] - f[:-1]
    dup = same & (step == 0)
    if dup.any():
        k = int(np.argmax(dup)) + 1
        raise SourceError(
            f"duplicate row for frame {f[k]} and id {i[k]} (first at line {int(order[k - 1]) + 2})",
            path,
            line=int(order[k]) + 2,
            column="frame",
        )
    gap = same & (step != 1)
    if gap.any():
        k = int(np.argmax(gap)) + 1
        raise SourceError(
            f"track {i[k]} jumps from frame {f[k - 1]} to {f[k]}: frames of a track must be contiguous",
            path,
            line=int(order[k]) + 2,
            column="frame",
        )


def _check_tracks_meta(
    tmeta: pa.Table, raw: pa.Table, ids: np.ndarray, frame: np.ndarray, order: np.ndarray, files: HighDFiles
) -> dict:
    """Check tracksMeta against tracks (ids, frame counts and spans, direction, class, box size) and return
    the agents' facts sorted by id: ids, direction, class (unified), length, width (m), first, last frame."""
    path = files.tracks_meta
    mid = tmeta.column("id").to_numpy()
    if len(np.unique(mid)) != len(mid):
        u, first, counts = np.unique(mid, return_index=True, return_counts=True)
        dup = u[counts > 1][0]
        line = int(np.flatnonzero(mid == dup)[1]) + 2
        raise SourceError(f"id {dup} appears more than once", path, line=line, column="id")
    # Per-track aggregates from tracks, vectorised over the id-sorted order.
    i_sorted, f_sorted = ids[order], frame[order]
    starts = np.flatnonzero(np.r_[True, i_sorted[1:] != i_sorted[:-1]])
    uid = i_sorted[starts]
    counts = np.diff(np.r_[starts, len(i_sorted)])
    first, last = f_sorted[starts], f_sorted[np.r_[starts[1:], len(i_sorted)] - 1]
    only_tracks = np.setdiff1d(uid, mid)
    if len(only_tracks):
        raise SourceError(f"track {only_tracks[0]} is in {files.tracks.name} but not in this file", path)
    only_meta = np.setdiff1d(mid, uid)
    if len(only_meta):
        line = int(np.flatnonzero(mid == only_meta[0])[0]) + 2
        raise SourceError(
            f"id {only_meta[0]} has no rows in {files.tracks.name}", path, line=line, column="id"
        )
    pos = np.searchsorted(uid, mid)
    for col, expected in (("numFrames", counts), ("initialFrame", first), ("finalFrame", last)):
        _check_column(tmeta, col, expected[pos], files, lambda got, want: got != want)
    direction = _check_direction(tmeta, raw, order, starts, counts, pos, files)
    classes = _classes(tmeta, path)
    for col, src_col in (("width", "width"), ("height", "height")):
        # highD keeps the box size constant per track; first value of each track stands for it.
        expected = raw.column(src_col).to_numpy()[order][starts][pos]
        _check_column(tmeta, col, expected, files, lambda got, want: np.abs(got - want) > 0.01)
    sort = np.argsort(mid)
    return {
        "ids": mid[sort],
        "direction": direction[sort],
        "class": [classes[k] for k in sort],
        "length": tmeta.column("width").to_numpy()[sort],
        "width": tmeta.column("height").to_numpy()[sort],
        "first": first[pos][sort],
        "last": last[pos][sort],
    }


def _check_column(tmeta: pa.Table, col: str, expected: np.ndarray, files: HighDFiles, differs) -> None:
    """tracksMeta column `col` against the value `expected` from tracks, row by row (`differs(got, want)`)."""
    got = tmeta.column(col).to_numpy()
    bad = differs(got, expected)
    if bad.any():
        k = int(np.argmax(bad))
        mid = tmeta.column("id")[k].as_py()
        raise SourceError(
            f"id {mid}: {col} is {got[k]} but {files.tracks.name} has {expected[k]}",
            files.tracks_meta,
            line=k + 2,
            column=col,
        )


def _check_direction(
    tmeta: pa.Table,
    raw: pa.Table,
    order: np.ndarray,
    starts: np.ndarray,
    counts: np.ndarray,
    pos: np.ndarray,
    files: HighDFiles,
) -> np.ndarray:
    """drivingDirection per tracksMeta row: 1 or 2, and agreeing with the sign of the track's mean
    xVelocity (direction 1 drives towards -x, direction 2 towards +x)."""
    path = files.tracks_meta
    direction = tmeta.column("drivingDirection").to_numpy()
    bad = (direction != 1) & (direction != 2)
    if bad.any():
        k = int(np.argmax(bad))
        raise SourceError(
            f"drivingDirection must be 1 or 2, got {direction[k]}",
            path,
            line=k + 2,
            column="drivingDirection",
        )
    vx_sorted = raw.column("xVelocity").to_numpy()[order]
    mean_vx = np.add.reduceat(vx_sorted, starts) / counts
    sign = np.sign(mean_vx[pos])
    wrong = ((direction == 1) & (sign > 0)) | ((direction == 2) & (sign < 0))
    if wrong.any():
        k = int(np.argmax(wrong))
        raise SourceError(
            f"id {tmeta.column('id')[k].as_py()}: drivingDirection {direction[k]} but its mean xVelocity in "
            f"{files.tracks.name} is {mean_vx[pos][k]:.2f} m/s (direction 1 drives towards -x, 2 towards +x)",
            path,
            line=k + 2,
            column="drivingDirection",
        )
    return direction


def _classes(tmeta: pa.Table, path: Path) -> list[str]:
    """The unified class of every tracksMeta row (highD's `Car`, `Truck`, ... case-insensitive)."""
    classes = []
    for k, c in enumerate(tmeta.column("class").to_pylist()):
        norm = CLASSES.get(c.strip().lower())
        if norm is None:
            raise SourceError(
                f"unknown class {c!r} (expected one of Car, Truck, Bus, Van, Motorcycle)",
                path,
                line=k + 2,
                column="class",
            )
        classes.append(norm)
    return classes


def _check_recording_meta(meta: dict, tmeta: pa.Table, path: Path) -> None:
    n = tmeta.num_rows
    if "numVehicles" in meta and meta["numVehicles"] != n:
        raise SourceError(
            f"numVehicles is {meta['numVehicles']} but tracksMeta has {n} vehicles",
            path,
            line=2,
            column="numVehicles",
        )
    classes = pc.utf8_lower(tmeta.column("class")).to_pylist()
    for col, cls in layout.CLASS_COUNTS.items():
        if col in meta:
            have = sum(1 for c in classes if c.strip() == cls)
            if meta[col] != have:
                raise SourceError(f"{col} is {meta[col]} but tracksMeta has {have}", path, line=2, column=col)


def _check_carriageways(meta: dict, tmeta: pa.Table, files: HighDFiles) -> None:
    """Every vehicle drives on a carriageway that has lane markings (drivingDirection 1: upper, 2: lower)."""
    direction = tmeta.column("drivingDirection").to_numpy()
    for d, name in layout.MARKINGS.items():
        if meta[name]:
            continue
        on = np.flatnonzero(direction == d)
        if len(on):
            vid = tmeta.column("id")[int(on[0])].as_py()
            raise SourceError(
                f"id {vid}: drivingDirection {d} but {files.recording_meta.name} has no {name} "
                "(that carriageway "
                f"has no lanes); {len(on)} vehicle(s) drive on it",
                files.tracks_meta,
                line=int(on[0]) + 2,
                column="drivingDirection",
            )
