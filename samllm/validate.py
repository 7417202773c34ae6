"""Consistency validator for unified recordings and raw highD files.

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
`check_highd(path)` adds what only the raw files hold (tracksMeta numLaneChanges against laneId) to the
checks above, and reports a file the converter rejects as one problem.

"Along the road" is s = x * travel_direction of the carriageway (m), so ahead means larger s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from samllm.errors import SamllmError
from samllm.lanes import count_lane_changes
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
    problems: list[str] = []
    warnings: list[str] = []
    tr, ag = rec.tracks, rec.agents
    names = set(tr.column_names)
    frame = tr.column("frame").to_numpy().astype(np.int64)
    agent = tr.column("agent_id").to_numpy().astype(np.int64)
    ids = ag.column("agent_id").to_numpy().astype(np.int64)
    meta = rec.meta

    # Values: positions, speeds and sizes must be finite (a crafted MCAP can carry NaN where highD cannot).
    for col in ("x", "y", "vx", "vy", "ax", "ay", "heading", "length", "width"):
        if col in names:
            v = tr.column(col).to_numpy(zero_copy_only=False).astype(np.float64)
            bad = ~np.isfinite(v) & ~np.asarray(tr.column(col).is_null())
            if bad.any():
                problems.append(
                    f"tracks.{col}: {int(bad.sum())} non-finite value(s) (e.g. {_examples(bad, frame, agent)})"
                )

    # Meta counts.
    if meta.get("num_agents") is not None and int(meta["num_agents"]) != ag.num_rows:
        problems.append(f"recordings.num_agents is {meta['num_agents']} but agents has {ag.num_rows} rows")
    in_tracks = np.unique(agent)
    no_rows = np.setdiff1d(ids, in_tracks)
    if len(no_rows):
        problems.append(
            f"agents: {len(no_rows)} agent(s) have no rows in tracks (e.g. {no_rows[:3].tolist()})"
        )
    if len(frame):
        first = int(meta.get("first_frame", frame.min()))
        span = int(frame.max()) - first + 1
        if meta.get("num_frames") is not None and int(meta["num_frames"]) != span:
            problems.append(
                f"recordings.num_frames is {meta['num_frames']} but tracks span frames {first}..{frame.max()} ({span})"
            )
        if (
            meta.get("duration") is not None
            and abs(float(meta["duration"]) - (span - 1) / rec.frame_rate) > 1e-6
        ):
            problems.append(
                f"recordings.duration is {meta['duration']} s but (num_frames - 1) / frame_rate is "
                f"{(span - 1) / rec.frame_rate} s"
            )

    # Agents against tracks.
    order = np.lexsort((frame, agent))
    a_s, f_s = agent[order], frame[order]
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
            problems.append(
                f"agents.{col} disagrees with tracks for {int(bad.sum())} agent(s): "
                + ", ".join(f"agent {uid[known][i]}: {got[i]} vs {values[known][i]}" for i in k)
            )
    gap = (a_s[1:] == a_s[:-1]) & (np.diff(f_s) != 1)
    if gap.any():
        k = np.flatnonzero(gap)[:3]
        problems.append(
            f"tracks: {int(gap.sum())} gap(s) in a track's frames: "
            + ", ".join(f"agent {a_s[i]} frame {f_s[i]} -> {f_s[i + 1]}" for i in k)
        )
    lane = tr.column("lane_id").fill_null(0).to_numpy().astype(np.int64)
    changes = count_lane_changes(agent, frame, lane)
    nlc = ag.column("num_lane_changes").to_numpy()
    bad = [
        (int(a), int(n), changes.get(int(a), 0))
        for a, n in zip(ids, nlc, strict=True)
        if changes.get(int(a), 0) != n
    ]
    if bad:
        problems.append(
            f"agents.num_lane_changes disagrees with lane_id changes for {len(bad)} agent(s): "
            + ", ".join(f"agent {a}: {n} vs {c}" for a, n, c in bad[:3])
        )

    # Geometry per row, for the neighbour and gap checks.
    cw_agent = ag.column("driving_direction").to_numpy().astype(np.int64)
    row_pos = np.clip(np.searchsorted(ids, agent), 0, max(len(ids) - 1, 0))
    cw = cw_agent[row_pos] if len(ids) else np.zeros(len(agent), np.int64)
    travel = {
        int(r["carriageway"]): int(r["travel_direction"])
        for r in rec.lanes.select(["carriageway", "travel_direction"]).to_pylist()
    }
    td = np.array([travel.get(int(c), 1) for c in range(int(cw.max()) + 1)])[cw] if len(cw) else np.zeros(0)
    s = tr.column("x").to_numpy() * td
    half = tr.column("length").to_numpy() / 2.0
    lat = tr.column("y").to_numpy() * td  # across the road, + to the driver's left
    half_w = tr.column("width").to_numpy() / 2.0
    straddle = _straddles_marking(rec, cw, lane, tr.column("x").to_numpy(), tr.column("y").to_numpy(), half_w)
    vx = tr.column("vx").to_numpy()

    # Row lookup by (frame, agent).
    key = frame * (int(agent.max()) + 1 if len(agent) else 1) + agent
    key_order = np.argsort(key, kind="stable")
    key_sorted = key[key_order]
    mult = int(agent.max()) + 1 if len(agent) else 1
    for col, (offset, side) in NEIGHBOURS.items():
        if col not in names:
            continue
        arr = tr.column(col)
        valid = ~np.asarray(arr.is_null())
        if not valid.any():
            continue
        nb = arr.fill_null(0).to_numpy().astype(np.int64)
        rows = np.flatnonzero(valid)
        q = frame[rows] * mult + nb[rows]
        p = np.minimum(np.searchsorted(key_sorted, q), len(key_sorted) - 1)
        # Compare the row found, not only its key: an id outside [0, mult) would alias another frame's agent.
        hit = key_order[p]
        found = (agent[hit] == nb[rows]) & (frame[hit] == frame[rows])
        if (~found).any():
            m = np.zeros(len(frame), bool)
            m[rows[~found]] = True
            problems.append(
                f"tracks.{col}: {int((~found).sum())} row(s) name an agent with no row in that frame "
                f"(e.g. {_examples(m, frame, agent, nb)})"
            )
        rows = rows[found]
        other = key_order[p[found]]
        wrong_cw = cw[other] != cw[rows]
        has_lanes = (lane[rows] != 0) & (lane[other] != 0)
        wrong_lane = ~wrong_cw & has_lanes & (lane[other] != lane[rows] + offset)
        ds = s[other] - s[rows]
        if side == "ahead":
            wrong_side = ds <= 0
        elif side == "behind":
            wrong_side = ds >= 0
        else:
            wrong_side = np.abs(ds) >= half[other] + half[rows] + EPS
        wrong_side &= ~wrong_cw
        # A box across a marking is in the lane of its centre for samllm and maybe not for the source.
        artefact = wrong_lane & (straddle[rows] | straddle[other])
        if artefact.any():
            m = np.zeros(len(frame), bool)
            m[rows[artefact]] = True
            lane_word = "same" if offset == 0 else ("left" if offset > 0 else "right")
            warnings.append(
                f"tracks.{col}: {int(artefact.sum())} row(s) where the neighbour is not on the {lane_word} "
                f"lane by lane_id but one of the two rides a lane marking (lane-assignment artefact; e.g. "
                f"{_examples(m, frame, agent, nb)})"
            )
        wrong_lane &= ~artefact
        for bad_m, what in (
            (wrong_cw, "is on another carriageway"),
            (
                wrong_lane,
                f"is not on the {'same' if offset == 0 else ('left' if offset > 0 else 'right')} lane",
            ),
            (
                wrong_side,
                {
                    "ahead": "is not ahead",
                    "behind": "is not behind",
                    "alongside": "does not overlap along the road",
                }[side],
            ),
        ):
            if bad_m.any():
                m = np.zeros(len(frame), bool)
                m[rows[bad_m]] = True
                problems.append(
                    f"tracks.{col}: {int(bad_m.sum())} row(s) where the neighbour {what} "
                    f"(e.g. {_examples(m, frame, agent, nb)})"
                )
        if col == "preceding_id" and "preceding_vx" in names:
            pvx = tr.column("preceding_vx").to_numpy(zero_copy_only=False)[rows].astype(np.float64)
            bad_v = np.isfinite(pvx) & (np.abs(pvx - vx[other]) > VX_TOLERANCE)
            if bad_v.any():
                m = np.zeros(len(frame), bool)
                m[rows[bad_v]] = True
                problems.append(
                    f"tracks.preceding_vx: {int(bad_v.sum())} row(s) differ from the preceding "
                    f"vehicle's vx (e.g. {_examples(m, frame, agent)})"
                )

    # Gaps.
    if "dhw" in names:
        dhw = tr.column("dhw").to_numpy(zero_copy_only=False).astype(np.float64)
        neg = np.isfinite(dhw) & (dhw < 0)
        if neg.any():
            # Boxes that really intersect are reported below as errors; a negative source headway by itself
            # comes from the source's lane assignment (its "preceding" vehicle rides the marking beside).
            warnings.append(
                f"tracks.dhw: {int(neg.sum())} negative gap(s) in the source's headways (lane-assignment "
                f"artefact unless the boxes intersect; e.g. {_examples(neg, frame, agent)})"
            )
    problems += _intersections(frame, agent, cw, s, lat, half, half_w)
    on_lane = np.flatnonzero(lane != 0)
    if len(on_lane):
        group = frame[on_lane] * 1024 + cw[on_lane] * 64 + lane[on_lane]
        o = on_lane[np.lexsort((s[on_lane], group))]
        g = frame[o] * 1024 + cw[o] * 64 + lane[o]
        a, b = o[:-1], o[1:]
        overlap = (g[1:] == g[:-1]) & (s[b] - half[b] < s[a] + half[a] - EPS)
        beside = overlap & (np.abs(lat[b] - lat[a]) >= half_w[a] + half_w[b] - EPS)
        if beside.any():
            k = np.flatnonzero(beside)[:3]
            warnings.append(
                f"tracks: {int(beside.sum())} pair(s) of boxes overlap along the road on one lane but "
                "side by side (a vehicle riding a marking: lane-assignment artefact), e.g. "
                + ", ".join(f"frame {frame[o[i]]} agents {agent[o[i]]}/{agent[o[i + 1]]}" for i in k)
            )

    # Source lane ids against the computed ones.
    if "src_lane_id" in names:
        src = tr.column("src_lane_id").fill_null(-1).to_numpy().astype(np.int64)
        m = (lane != 0) & (src >= 0)
        pairs = (
            np.unique(np.stack([cw[m], src[m], lane[m]], axis=1), axis=0)
            if m.any()
            else np.zeros((0, 3), int)
        )
        for c in np.unique(pairs[:, 0]):
            pc_ = pairs[pairs[:, 0] == c]
            if len(np.unique(pc_[:, 1])) != len(pc_) or len(np.unique(pc_[:, 2])) != len(pc_):
                problems.append(
                    f"tracks.src_lane_id does not map one-to-one to lane_id on carriageway {c}: pairs "
                    + ", ".join(f"{a}->{b}" for _, a, b in pc_[:8])
                )
    return CheckResult(problems, warnings)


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
    """Per row: the box crosses one of its lane's two markings (its centre is less than half its width away)."""
    from samllm.samples.tracks import _LaneGeometry

    geo = _LaneGeometry(rec.lanes)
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


def check_highd(path: Path) -> list[str]:
    """Errors of raw highD recording(s) at `path` (see inspect_highd)."""
    return inspect_highd(path).errors


def inspect_highd(path: Path) -> CheckResult:
    """Errors and warnings of raw highD recording(s) at `path` (folder, prefix or file): the converter's own
    checks (a rejected file is one error), tracksMeta numLaneChanges against laneId changes, then
    `inspect_recording` on the converted recording. Messages start with the recording id."""
    import pyarrow as pa

    from samllm.converters.csv_table import read_typed_csv
    from samllm.converters.highd import find_recordings, read_recording

    problems: list[str] = []
    warnings: list[str] = []
    for files in find_recordings(Path(path)):
        rid = files.recording_id
        try:
            rec = read_recording(files)
        except SamllmError as exc:
            problems.append(f"{rid}: {exc}")
            continue
        tmeta = read_typed_csv(
            files.tracks_meta, {"id": pa.int64(), "numLaneChanges": pa.int64()}, optional=set()
        )
        raw = read_typed_csv(
            files.tracks, {"frame": pa.int64(), "id": pa.int64(), "laneId": pa.int64()}, optional=set()
        )
        changes = count_lane_changes(
            raw.column("id").to_numpy(), raw.column("frame").to_numpy(), raw.column("laneId").to_numpy()
        )
        bad = [
            (int(i), int(n), changes.get(int(i), 0))
            for i, n in zip(
                tmeta.column("id").to_numpy(), tmeta.column("numLaneChanges").to_numpy(), strict=True
            )
            if changes.get(int(i), 0) != n
        ]
        if bad:
            problems.append(
                f"{rid}: {files.tracks_meta.name}: numLaneChanges disagrees with laneId changes for "
                f"{len(bad)} vehicle(s): " + ", ".join(f"id {i}: {n} vs {c}" for i, n, c in bad[:3])
            )
        res = inspect_recording(rec)
        problems += [f"{rid}: {p}" for p in res.errors]
        warnings += [f"{rid}: {p}" for p in res.warnings]
    return CheckResult(problems, warnings)
