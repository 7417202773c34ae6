"""Consistency validator for unified recordings (what every source's recordings must satisfy).

`check_recording(rec)` returns human-readable problems (an empty list means consistent):
- meta counts: num_agents, num_frames and duration agree with the tables;
- agents: first/last frame and num_lane_changes agree with the tracks; frames of a track are contiguous;
- neighbour ids (when the source gives them): the neighbour has a row in the same frame, drives on the
  same carriageway, on the right lane (same lane for preceding/following, lane_id + 1 for left*,
  lane_id - 1 for right*) and on the right side (ahead for *preceding, behind for *following, boxes
  overlapping along the road for *alongside); preceding_vx is the preceding vehicle's vx;
- boxes: no two boxes of one carriageway intersecting in 2-D in the same frame (physically impossible);
- src_lane_id and lane_id map one-to-one on each carriageway.
Real tracking data also shows lane-assignment artefacts, reported as warnings (`inspect_recording`), not
errors: a vehicle riding a marking beside a vehicle in the next lane overlaps it along the road "on one
lane", the source may give it a negative headway, and a source neighbour may sit on the "wrong" lane.
`samllm.converters.highd_check.check_highd(path)` adds what only the raw highD files hold (tracksMeta
numLaneChanges against laneId) to the checks above, and reports a file the converter rejects as one problem.

"Along the road" is s = x * travel_direction of the carriageway (m), so ahead means larger s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from samllm.lanes import LaneGeometry, count_lane_changes
from samllm.recording import Recording

NEIGHBOURS = {  # column -> (lane offset towards the driver's left, side)
    "preceding_id": (0, "ahead"),
    "following_id": (0, "behind"),
    "left_preceding_id": (1, "ahead"),
    "left_alongside_id": (1, "alongside"),
    "left_following_id": (1, "behind"),
    "right_preceding_id": (-1, "ahead"),
    "right_alongside_id": (-1, "alongside"),
    "right_following_id": (-1, "behind"),
}
EPS = 1e-6  # m: boxes closer than this touch rather than overlap (positions are sums of cm-rounded values)
VX_TOLERANCE = 0.015  # m/s: values are rounded to cm/s in highD files


def _examples(
    mask: np.ndarray, frame: np.ndarray, agent: np.ndarray, other: np.ndarray | None = None, n: int = 3
) -> str:
    idx = np.flatnonzero(mask)[:n]
    if other is None:
        return ", ".join(f"frame {frame[k]} agent {agent[k]}" for k in idx)
    return ", ".join(f"frame {frame[k]} agent {agent[k]} -> {other[k]}" for k in idx)


@dataclass
class CheckResult:
    """What the validator found.

    Attributes:
        errors: inconsistencies and physically impossible states (two boxes intersecting in 2-D).
        warnings: lane-assignment artefacts that real tracking data shows (a vehicle riding a marking beside
            a vehicle in the next lane: along-road overlap "on one lane", negative source gaps, a source
            neighbour on the "wrong" lane); the data is usable.
    """

    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def check_recording(rec: Recording) -> list[str]:
    """Errors found in `rec` (human-readable, each naming the table, field and example rows)."""
    return inspect_recording(rec).errors


def inspect_recording(rec: Recording) -> CheckResult:
    """Errors and warnings of `rec` (see CheckResult)."""
    c = _Rows.of(rec)
    _check_values(c)
    _check_on_lanes(c, rec)
    _check_meta(c, rec)
    _check_agents(c)
    _geometry(c, rec)
    for col, (offset, side) in NEIGHBOURS.items():
        if col in c.names:
            _check_neighbour(c, col, offset, side)
    _check_gaps(c)
    _check_src_lanes(c)
    return CheckResult(c.problems, c.warnings)


@dataclass
class _Rows:
    """The tracks' columns the checks share, and what they found (in the order they are run)."""

    tr: Any
    ag: Any
    names: set[str]
    frame: np.ndarray
    agent: np.ndarray
    ids: np.ndarray
    lane: np.ndarray
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    # Geometry per row (`_geometry`): carriageway, s along the road and lateral offset (m, + to the
    # driver's left), half length and half width (m), straddling a marking, vx (m/s).
    cw: np.ndarray = field(default_factory=lambda: np.zeros(0))
    s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lat: np.ndarray = field(default_factory=lambda: np.zeros(0))
    half: np.ndarray = field(default_factory=lambda: np.zeros(0))
    half_w: np.ndarray = field(default_factory=lambda: np.zeros(0))
    straddle: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    vx: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @classmethod
    def of(cls, rec: Recording) -> _Rows:
        tr, ag = rec.tracks, rec.agents
        return cls(
            tr=tr,
            ag=ag,
            names=set(tr.column_names),
            frame=tr.column("frame").to_numpy().astype(np.int64),
            agent=tr.column("agent_id").to_numpy().astype(np.int64),
            ids=ag.column("agent_id").to_numpy().astype(np.int64),
            lane=tr.column("lane_id").fill_null(0).to_numpy().astype(np.int64),
        )


#: More than this share of vehicle states on no lane is an error: the lane markings miss the traffic.
MAX_OFF_LANE = 0.5


def _check_on_lanes(c: _Rows, rec: Recording) -> None:
    """Most vehicle states lie on a lane of the recording's road: markings swapped between carriageways or
    shifted off the road put every row on no lane (no samples), which `info --check` called "ok"."""
    if rec.lanes.num_rows == 0 or not len(c.lane):
        return
    off = float(np.mean(c.lane == 0))
    if off > MAX_OFF_LANE:
        c.problems.append(
            f"tracks.lane_id: {off:.0%} of the vehicle states lie on no lane of the road (lane markings "
            "swapped between carriageways, shifted off the road, or in other units?)"
        )


def _check_values(c: _Rows) -> None:
    """Positions, speeds and sizes must be finite (a crafted MCAP can carry NaN where highD cannot)."""
    for col in ("x", "y", "vx", "vy", "ax", "ay", "heading", "length", "width"):
        if col in c.names:
            v = c.tr.column(col).to_numpy(zero_copy_only=False).astype(np.float64)
            bad = ~np.isfinite(v) & ~np.asarray(c.tr.column(col).is_null())
            if bad.any():
                c.problems.append(
                    f"tracks.{col}: {int(bad.sum())} non-finite value(s) "
                    f"(e.g. {_examples(bad, c.frame, c.agent)})"
                )


def _check_meta(c: _Rows, rec: Recording) -> None:
    """The recordings row's counts (num_agents, num_frames, duration) against the tables."""
    meta, frame = rec.meta, c.frame
    if meta.get("num_agents") is not None and int(meta["num_agents"]) != c.ag.num_rows:
        c.problems.append(
            f"recordings.num_agents is {meta['num_agents']} but agents has {c.ag.num_rows} rows"
        )
    no_rows = np.setdiff1d(c.ids, np.unique(c.agent))
    if len(no_rows):
        c.problems.append(
            f"agents: {len(no_rows)} agent(s) have no rows in tracks (e.g. {no_rows[:3].tolist()})"
        )
    if not len(frame):
        return
    first = int(meta.get("first_frame", frame.min()))
    span = int(frame.max()) - first + 1
    if meta.get("num_frames") is not None and int(meta["num_frames"]) != span:
        c.problems.append(
            f"recordings.num_frames is {meta['num_frames']} but tracks span frames {first}..{frame.max()} "
            f"({span})"
        )
    if meta.get("duration") is not None and abs(float(meta["duration"]) - (span - 1) / rec.frame_rate) > 1e-6:
        c.problems.append(
            f"recordings.duration is {meta['duration']} s but (num_frames - 1) / frame_rate is "
            f"{(span - 1) / rec.frame_rate} s"
        )


def _check_agents(c: _Rows) -> None:
    """agents' first/last frame and num_lane_changes against the tracks; contiguous frames per track."""
    ids, ag = c.ids, c.ag
    order = np.lexsort((c.frame, c.agent))
    a_s, f_s = c.agent[order], c.frame[order]
    starts = np.flatnonzero(np.r_[True, a_s[1:] != a_s[:-1]]) if len(a_s) else np.zeros(0, dtype=np.int64)
    ends = np.r_[starts[1:], len(a_s)]
    uid = a_s[starts]
    pos = np.searchsorted(ids, uid)
    known = (
        (pos < len(ids)) & (ids[np.minimum(pos, len(ids) - 1)] == uid)
        if len(ids)
        else np.zeros(len(uid), bool)
    )
    for col, values in (("first_frame", f_s[starts]), ("last_frame", f_s[ends - 1] if len(ends) else ends)):
        got = ag.column(col).to_numpy().astype(np.int64)[pos[known]]
        bad = got != values[known]
        if bad.any():
            k = np.flatnonzero(bad)[:3]
            c.problems.append(
                f"agents.{col} disagrees with tracks for {int(bad.sum())} agent(s): "
                + ", ".join(f"agent {uid[known][i]}: {got[i]} vs {values[known][i]}" for i in k)
            )
    gap = (a_s[1:] == a_s[:-1]) & (np.diff(f_s) != 1)
    if gap.any():
        k = np.flatnonzero(gap)[:3]
        c.problems.append(
            f"tracks: {int(gap.sum())} gap(s) in a track's frames: "
            + ", ".join(f"agent {a_s[i]} frame {f_s[i]} -> {f_s[i + 1]}" for i in k)
        )
    changes = count_lane_changes(c.agent, c.frame, c.lane)
    nlc = ag.column("num_lane_changes").to_numpy()
    bad_lc = [
        (int(a), int(n), changes.get(int(a), 0))
        for a, n in zip(ids, nlc, strict=True)
        if changes.get(int(a), 0) != n
    ]
    if bad_lc:
        c.problems.append(
            f"agents.num_lane_changes disagrees with lane_id changes for {len(bad_lc)} agent(s): "
            + ", ".join(f"agent {a}: {n} vs {ch}" for a, n, ch in bad_lc[:3])
        )


def _geometry(c: _Rows, rec: Recording) -> None:
    """Per-row carriageway and road-frame geometry, for the neighbour and gap checks."""
    tr, ids, agent = c.tr, c.ids, c.agent
    cw_agent = c.ag.column("driving_direction").to_numpy().astype(np.int64)
    row_pos = np.clip(np.searchsorted(ids, agent), 0, max(len(ids) - 1, 0))
    cw = cw_agent[row_pos] if len(ids) else np.zeros(len(agent), np.int64)
    travel = {
        int(r["carriageway"]): int(r["travel_direction"])
        for r in rec.lanes.select(["carriageway", "travel_direction"]).to_pylist()
    }
    td = np.array([travel.get(int(k), 1) for k in range(int(cw.max()) + 1)])[cw] if len(cw) else np.zeros(0)
    c.cw = cw
    c.s = tr.column("x").to_numpy() * td
    c.half = tr.column("length").to_numpy() / 2.0
    c.lat = tr.column("y").to_numpy() * td  # across the road, + to the driver's left
    c.half_w = tr.column("width").to_numpy() / 2.0
    c.straddle = _straddles_marking(
        rec, cw, c.lane, tr.column("x").to_numpy(), tr.column("y").to_numpy(), c.half_w
    )
    c.vx = tr.column("vx").to_numpy()


def _check_neighbour(c: _Rows, col: str, offset: int, side: str) -> None:
    """One neighbour column: the neighbour has a row in the frame, on the same carriageway, on the lane
    `offset` to the driver's left and on `side` ("ahead", "behind", "alongside"); preceding_vx matches."""
    arr = c.tr.column(col)
    valid = ~np.asarray(arr.is_null())
    if not valid.any():
        return
    frame, agent = c.frame, c.agent
    nb = arr.fill_null(0).to_numpy().astype(np.int64)
    rows = np.flatnonzero(valid)
    found, hit = _find_rows(frame, agent, frame[rows], nb[rows])

    def report(mask: np.ndarray, text: str, to: list[str], show: np.ndarray | None = nb) -> None:
        m = np.zeros(len(frame), bool)
        m[rows[mask]] = True
        to.append(text.format(n=int(mask.sum()), e=_examples(m, frame, agent, show)))

    if (~found).any():
        report(
            ~found,
            f"tracks.{col}: {{n}} row(s) name an agent with no row in that frame (e.g. {{e}})",
            c.problems,
        )
    rows, other = rows[found], hit[found]
    wrong_cw, wrong_lane, wrong_side = _misplaced(c, rows, other, offset, side)
    # A box across a marking is in the lane of its centre for samllm and maybe not for the source.
    artefact = wrong_lane & (c.straddle[rows] | c.straddle[other])
    lane_word = "same" if offset == 0 else ("left" if offset > 0 else "right")
    if artefact.any():
        report(
            artefact,
            f"tracks.{col}: {{n}} row(s) where the neighbour is not on the {lane_word} lane by lane_id "
            "but one "
            "of the two rides a lane marking (lane-assignment artefact; e.g. {e})",
            c.warnings,
        )
    wrong_lane &= ~artefact
    side_text = {
        "ahead": "is not ahead",
        "behind": "is not behind",
        "alongside": "does not overlap along the road",
    }
    for bad_m, what in (
        (wrong_cw, "is on another carriageway"),
        (wrong_lane, f"is not on the {lane_word} lane"),
        (wrong_side, side_text[side]),
    ):
        if bad_m.any():
            report(bad_m, f"tracks.{col}: {{n}} row(s) where the neighbour {what} (e.g. {{e}})", c.problems)
    if col == "preceding_id" and "preceding_vx" in c.names:
        pvx = c.tr.column("preceding_vx").to_numpy(zero_copy_only=False)[rows].astype(np.float64)
        bad_v = np.isfinite(pvx) & (np.abs(pvx - c.vx[other]) > VX_TOLERANCE)
        if bad_v.any():
            report(
                bad_v,
                "tracks.preceding_vx: {n} row(s) differ from the preceding vehicle's vx (e.g. {e})",
                c.problems,
                show=None,
            )


def _find_rows(
    frame: np.ndarray, agent: np.ndarray, q_frame: np.ndarray, q_agent: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(found, row index) of each (q_frame, q_agent) among the tracks' (frame, agent) rows."""
    mult = int(agent.max()) + 1 if len(agent) else 1
    key = frame * mult + agent
    key_order = np.argsort(key, kind="stable")
    key_sorted = key[key_order]
    p = np.minimum(np.searchsorted(key_sorted, q_frame * mult + q_agent), len(key_sorted) - 1)
    # Compare the row found, not only its key: an id outside [0, mult) would alias another frame's agent.
    hit = key_order[p]
    return (agent[hit] == q_agent) & (frame[hit] == q_frame), hit


def _misplaced(
    c: _Rows, rows: np.ndarray, other: np.ndarray, offset: int, side: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(on another carriageway, not on the lane `offset` to the left, not on `side`) per neighbour pair."""
    wrong_cw = c.cw[other] != c.cw[rows]
    has_lanes = (c.lane[rows] != 0) & (c.lane[other] != 0)
    wrong_lane = ~wrong_cw & has_lanes & (c.lane[other] != c.lane[rows] + offset)
    ds = c.s[other] - c.s[rows]
    if side == "ahead":
        wrong_side = ds <= 0
    elif side == "behind":
        wrong_side = ds >= 0
    else:
        wrong_side = np.abs(ds) >= c.half[other] + c.half[rows] + EPS
    return wrong_cw, wrong_lane, wrong_side & ~wrong_cw


def _check_gaps(c: _Rows) -> None:
    """Negative source headways and boxes overlapping side by side on one lane (warnings); boxes that
    intersect in 2-D (errors)."""
    frame, agent, lane, s, half, lat, half_w, cw = (
        c.frame,
        c.agent,
        c.lane,
        c.s,
        c.half,
        c.lat,
        c.half_w,
        c.cw,
    )
    if "dhw" in c.names:
        dhw = c.tr.column("dhw").to_numpy(zero_copy_only=False).astype(np.float64)
        neg = np.isfinite(dhw) & (dhw < 0)
        if neg.any():
            # Boxes that really intersect are reported below as errors; a negative source headway by itself
            # comes from the source's lane assignment (its "preceding" vehicle rides the marking beside).
            c.warnings.append(
                f"tracks.dhw: {int(neg.sum())} negative gap(s) in the source's headways (lane-assignment "
                f"artefact unless the boxes intersect; e.g. {_examples(neg, frame, agent)})"
            )
    c.problems += _intersections(frame, agent, cw, s, lat, half, half_w)
    on_lane = np.flatnonzero(lane != 0)
    if not len(on_lane):
        return
    group = frame[on_lane] * 1024 + cw[on_lane] * 64 + lane[on_lane]
    o = on_lane[np.lexsort((s[on_lane], group))]
    g = frame[o] * 1024 + cw[o] * 64 + lane[o]
    a, b = o[:-1], o[1:]
    overlap = (g[1:] == g[:-1]) & (s[b] - half[b] < s[a] + half[a] - EPS)
    beside = overlap & (np.abs(lat[b] - lat[a]) >= half_w[a] + half_w[b] - EPS)
    if beside.any():
        k = np.flatnonzero(beside)[:3]
        c.warnings.append(
            f"tracks: {int(beside.sum())} pair(s) of boxes overlap along the road on one lane but "
            "side by side (a vehicle riding a marking: lane-assignment artefact), e.g. "
            + ", ".join(f"frame {frame[o[i]]} agents {agent[o[i]]}/{agent[o[i + 1]]}" for i in k)
        )


def _check_src_lanes(c: _Rows) -> None:
    """Source lane ids map one-to-one to the computed lane ids on each carriageway."""
    if "src_lane_id" not in c.names:
        return
    lane, cw = c.lane, c.cw
    src = c.tr.column("src_lane_id").fill_null(-1).to_numpy().astype(np.int64)
    m = (lane != 0) & (src >= 0)
    pairs = (
        np.unique(np.stack([cw[m], src[m], lane[m]], axis=1), axis=0) if m.any() else np.zeros((0, 3), int)
    )
    for k in np.unique(pairs[:, 0]):
        pc_ = pairs[pairs[:, 0] == k]
        if len(np.unique(pc_[:, 1])) != len(pc_) or len(np.unique(pc_[:, 2])) != len(pc_):
            c.problems.append(
                f"tracks.src_lane_id does not map one-to-one to lane_id on carriageway {k}: pairs "
                + ", ".join(f"{a}->{b}" for _, a, b in pc_[:8])
            )


def _intersections(frame, agent, cw, s, lat, half, half_w) -> list[str]:
    """Pairs of boxes of one carriageway and frame that intersect in 2-D (physically impossible).

    Boxes are taken along the road (length along s, width across it). Rows are sorted by s within each
    (frame, carriageway) and each row is compared with the k-th next one for k = 1, 2, ... until no pair is
    within the longest possible reach along s, so every intersecting pair is found without an all-pairs
    comparison.
    """
    n = len(frame)
    if n < 2:
        return []
    group = frame * 8 + cw
    o = np.lexsort((s, group))
    g, so, lo, ho, wo = group[o], s[o], lat[o], half[o], half_w[o]
    reach = 2.0 * float(half.max())
    found_a: list[np.ndarray] = []
    found_b: list[np.ndarray] = []
    for k in range(1, n):
        same = g[k:] == g[:-k]
        close = same & (so[k:] - so[:-k] < reach)
        if not close.any():
            break
        hit = (
            close
            & (so[k:] - so[:-k] < ho[k:] + ho[:-k] - EPS)
            & (np.abs(lo[k:] - lo[:-k]) < wo[k:] + wo[:-k] - EPS)
        )
        idx = np.flatnonzero(hit)
        found_a.append(o[idx])
        found_b.append(o[idx + k])
    a = np.concatenate(found_a) if found_a else np.zeros(0, np.int64)
    b = np.concatenate(found_b) if found_b else np.zeros(0, np.int64)
    if not len(a):
        return []
    first = np.argsort(frame[a], kind="stable")[:3]
    return [
        f"tracks: {len(a)} pair(s) of boxes intersect (overlap along and across the road in one frame: "
        "physically impossible), e.g. "
        + ", ".join(f"frame {frame[a[i]]} agents {agent[a[i]]}/{agent[b[i]]}" for i in first)
    ]


def _straddles_marking(rec: Recording, cw, lane, x, y, half_w) -> np.ndarray:
    """Per row: the box crosses one of its lane's two markings (its centre is less than half its width
    away)."""
    geo = LaneGeometry(rec.lanes)
    out = np.zeros(len(lane), dtype=bool)
    keys = np.unique(np.stack([cw, lane], axis=1), axis=0) if len(lane) else np.zeros((0, 2), np.int64)
    for c, ln in keys:
        if (int(c), int(ln)) not in geo.rows:
            continue
        sel = (cw == c) & (lane == ln)
        for side in ("left", "right"):
            my = geo.marking_y(int(c), int(ln), side, x[sel])
            out[sel] |= np.abs(y[sel] - my) < half_w[sel]
    return out
