"""NGSIM vehicle trajectories (US-101, I-80) -> unified Recordings, one per location and 15-minute period.

Frames (see docs/schema.md): NGSIM's `Local_Y` is the longitudinal position of the vehicle's front and
`Local_X` the lateral position of the centre of its front, from the left edge of the section, in feet. The
map frame's x runs along the direction of travel and y to the driver's left, so the box centre is
x = (Local_Y - v_Length / 2) * 0.3048, y = -Local_X * 0.3048 (m); vx = v_Vel, ax = v_Acc (ft -> m, the
speed along the road); vy and ay are the central differences of y and vy over a vehicle's consecutive
frames (NGSIM gives no lateral speed). One carriageway (1), travelling towards +x.

Lanes come from the data: per mainline Lane_ID the median Local_X (robust to the outliers of the video
tracking), a marking between two adjacent lanes at the median lateral position where vehicles switch
between them (where NGSIM itself draws the line) or, with fewer than MIN_SWITCHES switches, midway between
the two lanes' medians; the outer edges half a lane beyond the outer medians. `lane_id` is the source's
Lane_ID in the lanes table's numbering (1 = rightmost), so lane changes are NGSIM's own, and each one's
crossing time (samples) is where the centre crosses the estimated marking between the two frames.
Auxiliary and ramp lanes (`ngsim_layout.LOCATIONS`) are not lanes (lane_id null: no lane-change or keep
samples there) unless `aux_lanes=True` adds them right of the mainline, one lane each in Lane_ID order.

Known defects are repaired and reported (an `NGSIMWarning` and the `ngsim.report` metadata record), never
silently: duplicated rows (the first kept), Vehicle_IDs reused across the periods of a combined file (one
recording per location and period), one-frame gaps (interpolated linearly; longer gaps are left as gaps),
unknown v_Class codes (class "unknown"). Jitter: `smooth_s` > 0 smooths Local_X and Local_Y per vehicle
(Gaussian, sigma in seconds) before anything is derived; off by default.
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from samllm.converters import ngsim_layout as layout
from samllm.converters.build import Agents, Column, States, build_recording, straight_road
from samllm.converters.ngsim_parse import Parsed, parse_file, sniff
from samllm.errors import SourceError, SourceNotFound
from samllm.recording import Recording

SOURCE = "NGSIM"
FT = layout.FT
F64, I64, I16 = pa.float64(), pa.int64(), pa.int16()
#: Switches between two lanes needed to place their marking at the switches' median lateral position.
MIN_SWITCHES = 10
#: At most this many files are looked at when a folder is searched for NGSIM files (bounded work).
MAX_FILES = 10_000
#: smooth_s above this (s) is refused: a 5 s Gaussian is no longer jitter removal.
MAX_SMOOTH_S = 5.0


class NGSIMWarning(UserWarning):
    """A defect of the NGSIM data was repaired or is worth knowing; the message names file and recording."""


@dataclass(frozen=True)
class Options:
    """Reader options: `location` (a name of ngsim_layout.LOCATIONS) for files without a Location column
    whose path does not name one; `aux_lanes`: auxiliary and ramp lanes as lanes too; `smooth_s`:
    Gaussian smoothing of the positions (sigma, s; 0 = off)."""

    location: str | None = None
    aux_lanes: bool = False
    smooth_s: float = 0.0

    @classmethod
    def of(cls, opts: dict[str, Any]) -> Options:
        """The options from the source's keywords (`ngsim_location`, `ngsim_aux_lanes`, `ngsim_smooth`).

        Raises:
            SourceError: an unknown location or a smoothing outside 0..MAX_SMOOTH_S s.
        """
        loc = opts.get("ngsim_location")
        if loc is not None and layout.location_named(str(loc)) is None:
            raise SourceError(f"unknown NGSIM location {loc!r} (one of {', '.join(layout.LOCATIONS)})")
        smooth = float(opts.get("ngsim_smooth") or 0.0)
        if not (np.isfinite(smooth) and 0.0 <= smooth <= MAX_SMOOTH_S):
            raise SourceError(f"--ngsim-smooth must be 0 to {MAX_SMOOTH_S:g} s, got {smooth!r}")
        return cls(None if loc is None else str(loc), bool(opts.get("ngsim_aux_lanes", False)), smooth)


# ---- finding the files ---------------------------------------------------------------------------------


def find_files(path: Path) -> list[Path]:
    """NGSIM trajectory files at `path`: the file itself, or those under a folder (recursively, name order).

    Raises:
        SourceNotFound, SourceError: nothing there, or nothing NGSIM-like.
    """
    path = Path(path)
    if not path.exists():
        raise SourceNotFound("no such file or folder", path)
    if path.is_file():
        if not path.name.lower().endswith(layout.SUFFIXES) or sniff(path) is None:
            raise SourceError("not an NGSIM trajectory file (.txt or .csv of the 18 published columns)", path)
        return [path]
    found = []
    for k, p in enumerate(sorted(path.rglob("*"))):
        if k >= MAX_FILES:
            break
        if p.is_file() and p.name.lower().endswith(layout.SUFFIXES) and not p.name.startswith("."):
            if sniff(p) is not None:
                found.append(p)
    if not found:
        raise SourceError("no NGSIM trajectory file (.txt or .csv) in this folder", path)
    return found


def looks_like_ngsim(path: Path) -> bool:
    """True when `path` is an NGSIM trajectory file or a folder holding some (first lines only)."""
    try:
        find_files(path)
    except SourceError:
        return False
    return True


# ---- one file -> its (location, period) groups --------------------------------------------------------


@dataclass
class Group:
    """The rows of one recording: one location and period of a file."""

    recording_id: str
    location: layout.Location | None
    rows: np.ndarray  # indices into the Parsed columns
    start_ms: int


def file_location(path: Path, opts: Options) -> layout.Location | None:
    """The location of a file without a Location column: the option, else a path part naming one."""
    if opts.location is not None:
        return layout.location_named(opts.location)
    for part in reversed(Path(path).parts):
        for token in re.split(r"[^A-Za-z0-9_-]+", part.lower()):
            loc = layout.location_named(token)
            if loc is not None and not token.isdigit():
                return loc
    return None


def groups(parsed: Parsed, opts: Options) -> list[Group]:
    """One group per (location, period), ordered by location name and start time.

    A period's rows share the clock origin Global_Time - Frame_ID * 100 ms (Frame_ID restarts with every
    15-minute file); a jump of more than PERIOD_SPLIT_MS in that origin starts a new period, so Vehicle_IDs
    reused across the periods of a combined file stay apart.
    """
    c = parsed.cols
    origin = c["Global_Time"] - c["Frame_ID"].astype(np.int64) * layout.FRAME_MS
    if parsed.loc_code is not None:
        locs = [
            (layout.location_named(n), n, np.flatnonzero(parsed.loc_code == k))
            for k, n in enumerate(parsed.locations)
        ]
    else:
        loc = file_location(parsed.path, opts)
        locs = [(loc, loc.name if loc else "", np.arange(parsed.rows))]
    out: list[Group] = []
    for loc, name, rows in sorted(locs, key=lambda t: t[1]):
        uo = np.unique(origin[rows])
        period = np.cumsum(np.r_[0, np.diff(uo) > layout.PERIOD_SPLIT_MS])
        row_period = period[np.searchsorted(uo, origin[rows])]
        for p in range(int(period[-1]) + 1):
            sel = rows[row_period == p]
            start = int(c["Global_Time"][sel].min())
            out.append(Group(_recording_id(parsed.path, loc, name, start), loc, sel, start))
        _warn_reused(parsed, name, rows, row_period)
    seen: dict[str, int] = {}
    for g in out:  # two periods starting in the same minute (never in the published files): keep ids unique
        seen[g.recording_id] = seen.get(g.recording_id, 0) + 1
        if seen[g.recording_id] > 1:
            g.recording_id += f"-{seen[g.recording_id]}"
    return out


def _recording_id(path: Path, loc: layout.Location | None, name: str, start_ms: int) -> str:
    """`<location>_<yyyymmdd>_<hhmm>`, the site's local time (the file's name where no location is known)."""
    local = _local_time(loc, start_ms)
    prefix = loc.name if loc else re.sub(r"[^A-Za-z0-9_.-]+", "-", name or Path(path).name.split(".")[0])
    prefix = prefix.strip("-.") or "ngsim"
    return f"{prefix[:40]}_{local:%Y%m%d_%H%M}"


def _local_time(loc: layout.Location | None, ms: int) -> datetime:
    tz: Any = UTC
    if loc is not None:
        try:
            from zoneinfo import ZoneInfo

            tz = ZoneInfo(loc.timezone)
        except Exception:  # noqa: BLE001 - no tz database: UTC, as the clock itself is
            tz = UTC
    return datetime.fromtimestamp(ms / 1000.0, tz)


def _warn_reused(parsed: Parsed, name: str, rows: np.ndarray, row_period: np.ndarray) -> None:
    n_periods = int(row_period.max()) + 1
    if n_periods < 2:
        return
    pairs = np.unique(
        np.stack([parsed.cols["Vehicle_ID"][rows].astype(np.int64), row_period], axis=1), axis=0
    )
    ids, counts = np.unique(pairs[:, 0], return_counts=True)
    reused = int((counts > 1).sum())
    if reused:
        warnings.warn(
            f"{parsed.path}: {name or 'the file'} holds {n_periods} periods and {reused} Vehicle_ID(s) are "
            "reused across them; each period is its own recording, so they stay apart",
            NGSIMWarning,
            stacklevel=3,
        )


def read_file(path: Path, opts: Options, parsed: Parsed | None = None) -> Iterator[Recording]:
    """The recordings of one NGSIM file, one per location and period, validated, one at a time.

    Raises:
        SourceError: naming the file, line and column of the first problem found.
    """
    parsed = parsed or parse_file(path)
    for g in groups(parsed, opts):
        yield build_group(parsed, g, opts)


# ---- one group -> a Recording --------------------------------------------------------------------------


@dataclass
class Report:
    """What was repaired in one recording (counts), carried in the `ngsim.report` metadata record."""

    rows: int = 0
    duplicate_rows: int = 0
    conflicting_duplicates: int = 0
    interpolated_frames: int = 0
    gaps_left: int = 0
    unknown_class_vehicles: int = 0
    unknown_class_codes: list[int] = field(default_factory=list)
    lane_changes: int = 0
    lane_changes_off_marking: int = 0
    off_mainline_rows: int = 0

    def defects(self) -> str:
        parts = []
        if self.duplicate_rows:
            parts.append(
                f"{self.duplicate_rows} duplicated row(s) dropped ({self.conflicting_duplicates} of them "
                "with other values: the first in the file kept)"
            )
        if self.interpolated_frames:
            parts.append(f"{self.interpolated_frames} one-frame gap(s) interpolated")
        if self.gaps_left:
            parts.append(f"{self.gaps_left} gap(s) longer than one frame left as they are")
        if self.unknown_class_vehicles:
            parts.append(
                f"{self.unknown_class_vehicles} vehicle(s) of unknown v_Class {self.unknown_class_codes} "
                "read as class 'unknown'"
            )
        return "; ".join(parts)


def build_group(parsed: Parsed, g: Group, opts: Options) -> Recording:
    """The validated Recording of one group's rows."""
    return build_recording(g.recording_id, **_assembled(parsed, g, opts))


def _assembled(parsed: Parsed, g: Group, opts: Options) -> dict[str, Any]:
    """build_recording's arguments for one group: the sorted, repaired columns are dropped on return, so
    they are not held while the tables are built (about 70 bytes a row less at the peak)."""
    c, rep = _sorted(parsed.cols, g.rows), Report(rows=len(g.rows))
    c = _drop_duplicates(c, rep)
    c = _fill_gaps(c, rep)
    if opts.smooth_s > 0:
        _smooth(c, opts.smooth_s * layout.FRAME_RATE)
    plan = _lane_plan(parsed.path, c, g.location, opts.aux_lanes, rep)
    states = _states(c)
    x_lo = float(np.floor(np.min(states.x - states.length / 2)))
    x_hi = float(np.ceil(np.max(states.x + states.length / 2)))
    lane_id = plan.lookup[c["Lane_ID"]]
    rep.off_mainline_rows = int((lane_id == 0).sum())
    agents = _agents(c, rep)
    if rep.defects():
        warnings.warn(f"{parsed.path} ({g.recording_id}): {rep.defects()}", NGSIMWarning, stacklevel=4)
    return {
        "states": states,
        "agents": agents,
        "lanes": straight_road(
            g.recording_id, [(1, +1, [0.0 - FT * m for m in plan.markings_ft])], (x_lo, x_hi)
        ),
        "source": SOURCE,
        "source_path": str(parsed.path),
        "frame_rate": layout.FRAME_RATE,
        "first_frame": int(c["Frame_ID"].min()),
        "lanes_inferred": True,
        "meta": _meta(g, c),
        "columns": _columns(c),
        "extra_metadata": {
            "ngsim.location": json.dumps(g.location.name if g.location else None),
            "ngsim.lanes": json.dumps(plan.described),
            "ngsim.report": json.dumps(asdict(rep)),
            "ngsim.options": json.dumps(asdict(opts)),
        },
        "where": str(parsed.path),
        "lane_id": lane_id,
    }


def _sorted(cols: dict[str, np.ndarray], rows: np.ndarray) -> dict[str, np.ndarray]:
    """The group's rows sorted by (vehicle, frame), file order kept among equals (stable)."""
    order = rows[np.lexsort((cols["Frame_ID"][rows], cols["Vehicle_ID"][rows]))]
    return {k: v[order] for k, v in cols.items()}


def _drop_duplicates(c: dict[str, np.ndarray], rep: Report) -> dict[str, np.ndarray]:
    vid, fr = c["Vehicle_ID"], c["Frame_ID"]
    dup = np.r_[False, (vid[1:] == vid[:-1]) & (fr[1:] == fr[:-1])]
    if not dup.any():
        return c
    # a duplicate differs when any kept value differs from the row before it (the first of the run kept)
    differs = np.zeros(len(vid), dtype=bool)
    for v in c.values():
        differs[1:] |= v[1:] != v[:-1]
    rep.duplicate_rows = int(dup.sum())
    rep.conflicting_duplicates = int((dup & differs).sum())
    keep = ~dup
    return {k: v[keep] for k, v in c.items()}


def _fill_gaps(c: dict[str, np.ndarray], rep: Report) -> dict[str, np.ndarray]:
    """One missing frame between two rows of a vehicle: a row inserted, values halfway (integer columns:
    the row before's, Global_Time + 100 ms). Longer gaps are counted and left."""
    vid, fr = c["Vehicle_ID"], c["Frame_ID"]
    same = vid[1:] == vid[:-1]
    step = fr[1:] - fr[:-1]
    k = np.flatnonzero(same & (step == 2))
    rep.gaps_left = int((same & (step > 2)).sum())
    rep.interpolated_frames = len(k)
    if not len(k):
        return c
    out = {}
    for name, v in c.items():
        if name == "Frame_ID":
            new = v[k] + 1
        elif name == "Global_Time":
            new = v[k] + layout.FRAME_MS
        elif layout.COLUMNS[name][1]:
            new = v[k]
        else:
            new = ((v[k].astype(np.float64) + v[k + 1]) / 2).astype(v.dtype)
        out[name] = np.insert(v, k + 1, new)
    return out


def _runs(c: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(same_prev, same_next): the row before / after is the same vehicle's previous / next frame."""
    vid, fr = c["Vehicle_ID"], c["Frame_ID"]
    prev, nxt = np.zeros(len(vid), dtype=bool), np.zeros(len(vid), dtype=bool)
    np.logical_and(vid[1:] == vid[:-1], fr[1:] == fr[:-1] + 1, out=prev[1:])
    nxt[:-1] = prev[1:]
    return prev, nxt


def _smooth(c: dict[str, np.ndarray], sigma_frames: float) -> None:
    """Gaussian smoothing of Local_X and Local_Y over each run of consecutive frames (in place)."""
    from scipy.ndimage import gaussian_filter1d

    prev, _ = _runs(c)
    starts = np.flatnonzero(~prev)
    ends = np.r_[starts[1:], len(prev)]
    for name in ("Local_X", "Local_Y"):
        v = c[name]
        for a, b in zip(starts, ends, strict=True):  # per run of a vehicle, not per row
            if b - a > 1:
                v[a:b] = gaussian_filter1d(v[a:b], sigma_frames, mode="nearest")


def _gradient(v: np.ndarray, prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
    """d v / d t (per s) over each vehicle's consecutive frames: central differences, one-sided at the ends
    of a run, 0 for a run of one row."""
    d = np.diff(v) * layout.FRAME_RATE
    out = np.zeros(len(v))
    out[:-1] = np.where(nxt[:-1], d, 0.0)  # forward differences where there is a next frame
    back = prev[1:]
    both = back & nxt[1:]
    out[1:][back & ~nxt[1:]] = d[back & ~nxt[1:]]  # backward at a run's last row
    out[1:][both] = (out[1:][both] + d[both]) / 2  # central: the mean of the two
    return out


def _states(c: dict[str, np.ndarray]) -> States:
    """NGSIM's feet in the map frame: the box centre from the front, y to the driver's left."""
    length = c["v_Length"].astype(np.float64) * FT
    x = c["Local_Y"] * FT - length / 2
    y = 0.0 - c["Local_X"] * FT
    prev, nxt = _runs(c)
    vx = c["v_Vel"].astype(np.float64) * FT
    vy = _gradient(y, prev, nxt)
    heading = np.where(np.hypot(vx, vy) >= 0.5, np.arctan2(vy, vx), 0.0)
    return States(
        frame=c["Frame_ID"].astype(np.int64),
        agent_id=c["Vehicle_ID"].astype(np.int64),
        x=x,
        y=y,
        vx=vx,
        vy=vy,
        ax=c["v_Acc"].astype(np.float64) * FT,
        ay=_gradient(vy, prev, nxt),
        heading=heading,
        length=length,
        width=c["v_Width"].astype(np.float64) * FT,
        carriageway=np.ones(len(x), dtype=np.int8),
    )


def _agents(c: dict[str, np.ndarray], rep: Report) -> Agents:
    """Per vehicle: class (its first row's v_Class), median length and width (m), first and last frame."""
    vid = c["Vehicle_ID"]
    starts = np.flatnonzero(np.r_[True, vid[1:] != vid[:-1]])
    ends = np.r_[starts[1:], len(vid)]
    codes = c["v_Class"][starts]
    cls = [layout.CLASSES.get(int(k), layout.UNKNOWN_CLASS) for k in codes]
    unknown = ~np.isin(codes, list(layout.CLASSES))
    rep.unknown_class_vehicles = int(unknown.sum())
    rep.unknown_class_codes = sorted({int(k) for k in codes[unknown]})
    return Agents(
        agent_id=vid[starts].astype(np.int64),
        cls=cls,
        length=_segment_median(vid, c["v_Length"], starts, ends) * FT,
        width=_segment_median(vid, c["v_Width"], starts, ends) * FT,
        driving_direction=np.ones(len(starts), dtype=np.int64),
        first_frame=c["Frame_ID"][starts].astype(np.int64),
        last_frame=c["Frame_ID"][ends - 1].astype(np.int64),
    )


def _segment_median(key: np.ndarray, v: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    s = v[np.lexsort((v, key))].astype(np.float64)
    n = ends - starts
    return (s[starts + (n - 1) // 2] + s[starts + n // 2]) / 2


def _columns(c: dict[str, np.ndarray]) -> dict[str, Column]:
    """NGSIM's own lane, neighbours and headways as unified columns (0 = no vehicle: null)."""
    prec, foll = c["Preceding"].astype(np.int64), c["Following"].astype(np.int64)
    none = prec == layout.NO_VEHICLE
    thw = c["Time_Headway"].astype(np.float64)
    return {
        "src_lane_id": (c["Lane_ID"].copy(), I16, None),
        "dhw": (c["Space_Headway"].astype(np.float64) * FT, F64, none),
        "thw": (thw, F64, none | (thw >= layout.NO_TIME_HEADWAY)),
        "preceding_id": (prec, I64, none),
        "following_id": (foll, I64, foll == layout.NO_VEHICLE),
    }


def _meta(g: Group, c: dict[str, np.ndarray]) -> dict[str, Any]:
    """Recordings-row fields: local month, weekday and start time, and the clock at t = 0 (ns)."""
    k = int(np.argmin(c["Frame_ID"]))
    origin_ms = int(c["Global_Time"][k])
    local = _local_time(g.location, int(c["Global_Time"].min()))
    return {
        "month": f"{local:%m.%Y}",
        "weekday": f"{local:%a}",
        "start_time": f"{local:%H:%M}",
        "time_origin_ns": origin_ms * 1_000_000,
    }


# ---- lanes ---------------------------------------------------------------------------------------------


@dataclass
class LanePlan:
    """Markings (Local_X, ft, left to right), source Lane_ID -> unified lane id (0 = none), described."""

    markings_ft: list[float]
    lookup: np.ndarray
    described: list[dict]


def _lane_plan(
    path: Path, c: dict[str, np.ndarray], loc: layout.Location | None, aux: bool, rep: Report
) -> LanePlan:
    src, lx = c["Lane_ID"], c["Local_X"]
    present = [int(v) for v in np.unique(src) if v > 0]
    other = loc.not_mainline if loc else {}
    main = [v for v in present if v not in other]
    if not main:
        raise SourceError(
            "no mainline lane: every row is on an auxiliary or ramp lane", path, column="Lane_ID"
        )
    med = {v: float(np.median(lx[src == v])) for v in present}
    for a, b in zip(main, main[1:], strict=False):
        if not med[a] < med[b]:
            raise SourceError(
                f"lane {a} (median Local_X {med[a]:.1f} ft) is not left of lane {b} ({med[b]:.1f} ft): "
                "Lane_ID must count from the left-most lane and Local_X from the left edge",
                path,
                column="Lane_ID",
            )
    prev, _ = _runs(c)
    inner = [_marking(c, prev, a, b, med, rep) for a, b in zip(main, main[1:], strict=False)]
    if inner:
        marks = [2 * med[main[0]] - inner[0], *inner, 2 * med[main[-1]] - inner[-1]]
    else:
        half = layout.DEFAULT_LANE_WIDTH_FT / 2
        marks = [med[main[0]] - half, med[main[0]] + half]
    # asked for, the auxiliary and ramp lanes are lanes right of the mainline in Lane_ID order, a mainline
    # lane wide each (the ramps lie beside the auxiliary lane at other Local_Y: no straight marking
    # separates them, but merges 7 -> 6 -> 5 are then single lane changes; an exit 6 -> 8 is two lanes)
    outer = sorted(v for v in present if v in other) if aux else []
    width = (marks[-1] - marks[0]) / len(main) if len(main) > 1 else layout.DEFAULT_LANE_WIDTH_FT
    marks += [marks[-1] + width * (i + 1) for i in range(len(outer))]
    n = len(marks) - 1
    lookup = np.zeros(int(src.max()) + 1 if len(src) else 1, dtype=np.int16)
    for i, v in enumerate(main + outer):
        lookup[v] = n - i
    described = [
        {
            "src_lane_id": v,
            "kind": other.get(v, "mainline"),
            "lane_id": int(lookup[v]) or None,
            "median_local_x_ft": round(med[v], 3),
        }
        for v in present
    ]
    return LanePlan(marks, lookup, described)


def _marking(
    c: dict[str, np.ndarray], prev: np.ndarray, a: int, b: int, med: dict[int, float], rep: Report
) -> float:
    """Local_X (ft) of the marking between adjacent lanes a (left) and b: the median position where
    vehicles switch between them (MIN_SWITCHES or more), else midway between the lanes' medians. Counts the
    switches and those whose two frames lie on one side of the marking (their crossing time is clipped to
    the switch's frames)."""
    src, lx = c["Lane_ID"], c["Local_X"]
    k = np.flatnonzero(prev[1:]) + 1  # rows k with the row before being the same vehicle's last frame
    sw = k[((src[k - 1] == a) & (src[k] == b)) | ((src[k - 1] == b) & (src[k] == a))]
    mids = (lx[sw - 1] + lx[sw]) / 2
    mark = float(np.median(mids)) if len(sw) >= MIN_SWITCHES else (med[a] + med[b]) / 2
    rep.lane_changes += len(sw)
    rep.lane_changes_off_marking += int(((lx[sw - 1] - mark) * (lx[sw] - mark) > 0).sum())
    return mark
