"""Lane-change statistics of unified recordings, with one set of definitions for real and simulated data.

Raw highD input goes through the highD converter first, so every figure is computed on the unified
tracks (map frame, y up) and means the same thing whatever the source. Definitions:

- Lateral coordinate: lat = y * travel_direction of the agent's carriageway (lanes table), lateral speed
  v_lat = vy * travel_direction; both are positive towards the driver's LEFT.
- Lane change: the rule samples are cut with, `samllm.samples.events.detect_lane_changes` (one definition
  for statistics and samples): `lane_id` changes by one between two consecutive frames of an agent that
  both have a lane; left when lane_id increases, right when it decreases. The crossing time `t_cross` is
  interpolated linearly between the two frames where the centre passes the marking between the lanes.
- Lateral movement of a change: the run of consecutive frames around the crossing in which the lateral
  speed towards the new lane, d * v_lat (d = +1 left, -1 right), exceeds `threshold` (default 0.05 m/s),
  grown from the frame of peak d * v_lat within 1 s of the crossing. The change is *complete* when that
  run starts and ends strictly inside the track (not cut off by the window edges or the recording).
- Duration (s): number of frames in the run / frame rate. Duration 5-95 (s): time between lat first
  covering 5 % and 95 % of the displacement. Displacement (m): d * (lat just after the run - lat just
  before it). Peak lateral speed (m/s): max of d * v_lat in the run. Only complete changes count here.
- Sample-complete: the track holds `history` s (default 2) before t_cross and `horizon` s (default 4)
  after it, the rule samples are extracted with.
- Visibility time of an agent (s): (last_frame - first_frame + 1) / frame_rate.
- Percentile summaries are median, 5th and 95th percentiles (numpy's linear interpolation).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from samllm.recording import Recording
from samllm.timegrid import DEFAULT as DEFAULT_GRID

DEFAULT_THRESHOLD = 0.05  # m/s
PEAK_SEARCH = 1.0  # s either side of the crossing in which the peak lateral speed is looked for

EVENT_FIELDS = (
    "agent_id",
    "frame",
    "t_cross",
    "direction",
    "carriageway",
    "from_lane",
    "to_lane",
    "complete",
    "duration",
    "duration_5_95",
    "displacement",
    "peak_lat_speed",
    "sample_complete",
)


_FLOAT_FIELDS = ("t_cross", "duration", "duration_5_95", "displacement", "peak_lat_speed")
_DTYPES = {"complete": bool, "sample_complete": bool, "direction": np.int8} | dict.fromkeys(
    _FLOAT_FIELDS, np.float64
)  # every other field is int64


@dataclass
class _LateralTracks:
    """Track columns sorted by (agent, frame), lateral ones signed positive to the driver's left."""

    agent: np.ndarray
    frame: np.ndarray
    t: np.ndarray  # s
    lane: np.ndarray  # 0: no lane
    carriageway: np.ndarray
    lat: np.ndarray  # y * travel_direction (m)
    vlat: np.ndarray  # vy * travel_direction (m/s)


def _lateral_tracks(rec: Recording) -> _LateralTracks:
    tr = rec.tracks
    agent = tr.column("agent_id").to_numpy()
    frame = tr.column("frame").to_numpy()
    order = np.lexsort((frame, agent))
    agent, frame = agent[order], frame[order]
    ag = rec.agents
    ids = ag.column("agent_id").to_numpy()
    cw_of_agent = ag.column("driving_direction").to_numpy().astype(np.int64)
    carriageway = cw_of_agent[np.searchsorted(ids, agent)]
    lanes = rec.lanes.to_pylist()
    travel = {int(r["carriageway"]): int(r["travel_direction"]) for r in lanes}
    td = np.array([travel.get(int(c), 1) for c in np.unique(carriageway)], dtype=np.float64)
    td = td[np.searchsorted(np.unique(carriageway), carriageway)] if len(carriageway) else td
    return _LateralTracks(
        agent=agent,
        frame=frame,
        t=tr.column("t").to_numpy()[order],
        lane=tr.column("lane_id").fill_null(0).to_numpy()[order].astype(np.int64),
        carriageway=carriageway,
        lat=tr.column("y").to_numpy()[order] * td,
        vlat=tr.column("vy").to_numpy()[order] * td,
    )


def lane_change_events(
    rec: Recording,
    threshold: float = DEFAULT_THRESHOLD,
    history: float = DEFAULT_GRID.history_s,
    horizon: float = DEFAULT_GRID.horizon_s,
) -> dict[str, np.ndarray]:
    """Every lane change of a recording, one entry per change (see the module docstring for definitions).

    Returns:
        Columns `EVENT_FIELDS`: agent_id, frame (first frame in the new lane), t_cross (s), direction
        (+1 left, -1 right), carriageway, from_lane, to_lane, complete (bool), duration (s), duration_5_95
        (s), displacement (m), peak_lat_speed (m/s) (NaN when not complete), sample_complete (bool).
    """
    from samllm.samples.events import LEFT, detect_lane_changes
    from samllm.samples.tracks import TrackIndex

    tk = _lateral_tracks(rec)
    index = TrackIndex(rec)  # rows in the same (agent, frame) order as tk
    changes = detect_lane_changes(index)
    apos, _ = index.agent_pos(changes.agent_id)
    cur, found = index.rows(apos, changes.frame_before + 1)  # first row in the new lane
    if not found.all():
        raise AssertionError("internal: a lane change without its frame")

    agent, t = tk.agent, tk.t
    seg_start = np.flatnonzero(np.r_[True, agent[1:] != agent[:-1]]) if len(agent) else np.zeros(0, int)
    seg_end = np.r_[seg_start[1:], len(agent)]
    seg_of_row = np.repeat(np.arange(len(seg_start)), seg_end - seg_start)

    ev: dict[str, list] = {k: [] for k in EVENT_FIELDS}
    fps = rec.frame_rate
    search = int(round(PEAK_SEARCH * fps))
    for i, intention, t_cross in zip(
        cur.tolist(), changes.intention.tolist(), changes.t_ins.tolist(), strict=True
    ):
        d = 1 if intention == LEFT else -1
        s0, s1 = int(seg_start[seg_of_row[i]]), int(seg_end[seg_of_row[i]])
        lo, hi = max(s0, i - search), min(s1, i + search + 1)
        dv = d * tk.vlat[s0:s1]
        peak = lo - s0 + int(np.argmax(dv[lo - s0 : hi - s0]))
        row = {
            "agent_id": int(agent[i]),
            "frame": int(tk.frame[i]),
            "t_cross": float(t_cross),
            "direction": d,
            "carriageway": int(tk.carriageway[i]),
            "from_lane": int(tk.lane[i - 1]),  # the last frame in the old lane (consecutive frames)
            "to_lane": int(tk.lane[i]),
            **_lateral_movement(dv, tk.lat[s0:s1], t[s0:s1], peak, d, threshold, fps),
            "sample_complete": bool(
                t_cross - t[s0] >= history - 1e-9 and t[s1 - 1] - t_cross >= horizon - 1e-9
            ),
        }
        for k in EVENT_FIELDS:
            ev[k].append(row[k])
    return {k: np.asarray(v, dtype=_DTYPES.get(k, np.int64)) for k, v in ev.items()}


def _lateral_movement(
    dv: np.ndarray, lat: np.ndarray, t: np.ndarray, peak: int, d: int, threshold: float, fps: float
) -> dict[str, bool | float]:
    """complete, duration, duration_5_95, displacement and peak_lat_speed of one change, from one agent's
    track: dv = d * v_lat, lat and t its rows, peak the row of peak dv near the crossing."""
    complete = False
    duration = d595 = disp = vpeak = np.nan
    if dv[peak] > threshold:
        below = np.flatnonzero(dv <= threshold)
        before, after = below[below < peak], below[below > peak]
        if len(before) and len(after):
            r0, r1 = int(before[-1]) + 1, int(after[0]) - 1  # run of frames above the threshold
            complete = True
            duration = (r1 - r0 + 1) / fps
            path = d * (lat[r0 - 1 : r1 + 2] - lat[r0 - 1])
            disp = float(path[-1])
            vpeak = float(dv[peak])
            tt = t[r0 - 1 : r1 + 2]
            if disp > 0:
                d595 = float(tt[np.argmax(path >= 0.95 * disp)] - tt[np.argmax(path >= 0.05 * disp)])
    return {
        "complete": complete,
        "duration": duration,
        "duration_5_95": d595,
        "displacement": disp,
        "peak_lat_speed": vpeak,
    }


def _percentiles(v: np.ndarray) -> dict[str, float | None]:
    v = v[np.isfinite(v)]
    if not len(v):
        return {"median": None, "p5": None, "p95": None, "n": 0}
    p5, med, p95 = np.percentile(v, [5, 50, 95])
    return {
        "median": round(float(med), 3),
        "p5": round(float(p5), 3),
        "p95": round(float(p95), 3),
        "n": int(len(v)),
    }


def _pooled(
    recordings: Iterable[Recording], threshold: float, history: float, horizon: float
) -> tuple[dict[str, np.ndarray], np.ndarray, int, int, int]:
    """(events of all recordings concatenated, visibility times (s), recordings, vehicles, vehicles that
    change lanes)."""
    events: list[dict[str, np.ndarray]] = []
    vis: list[np.ndarray] = []
    n_rec = n_veh = 0
    ids_changing = 0
    for rec in recordings:
        n_rec += 1
        ag = rec.agents
        n_veh += ag.num_rows
        vis.append(
            (ag.column("last_frame").to_numpy() - ag.column("first_frame").to_numpy() + 1) / rec.frame_rate
        )
        ev = lane_change_events(rec, threshold, history, horizon)
        ids_changing += len(np.unique(ev["agent_id"]))
        events.append(ev)
    ev = {k: np.concatenate([e[k] for e in events]) if events else np.zeros(0) for k in EVENT_FIELDS}
    return ev, np.concatenate(vis) if vis else np.zeros(0), n_rec, n_veh, ids_changing


def lane_change_stats(
    recordings: Iterable[Recording],
    threshold: float = DEFAULT_THRESHOLD,
    history: float = DEFAULT_GRID.history_s,
    horizon: float = DEFAULT_GRID.horizon_s,
) -> dict:
    """Lane-change statistics pooled over `recordings` (definitions in the module docstring).

    Returns:
        A JSON-ready dict: recordings, vehicles, visibility_s (median/p5/p95), lane_changes (total, left,
        right, by carriageway, per_vehicle, vehicles_changing_share), complete (count, left, right,
        per_vehicle, duration_s, duration_5_95_s, displacement_m, peak_lat_speed_mps), sample_complete
        (count, left, right, per_vehicle, by carriageway), threshold_mps, history_s, horizon_s.
    """
    ev, vis, n_rec, n_veh, ids_changing = _pooled(recordings, threshold, history, horizon)
    per_vehicle = lambda n: round(n / n_veh, 4) if n_veh else None  # noqa: E731
    d, cw = ev["direction"], ev["carriageway"]
    comp, samp = ev["complete"].astype(bool), ev["sample_complete"].astype(bool)

    def by_cw(mask: np.ndarray) -> dict[str, int]:
        return {str(int(c)): int(np.sum(mask & (cw == c))) for c in np.unique(cw)}

    return {
        "recordings": n_rec,
        "vehicles": n_veh,
        "threshold_mps": threshold,
        "history_s": history,
        "horizon_s": horizon,
        "visibility_s": _percentiles(vis),
        "lane_changes": {
            "total": int(len(d)),
            "left": int(np.sum(d > 0)),
            "right": int(np.sum(d < 0)),
            "by_carriageway": by_cw(np.ones(len(d), dtype=bool)),
            "per_vehicle": per_vehicle(len(d)),
            "vehicles_changing_share": per_vehicle(ids_changing),
        },
        "complete": {
            "count": int(comp.sum()),
            "left": int(np.sum(comp & (d > 0))),
            "right": int(np.sum(comp & (d < 0))),
            "per_vehicle": per_vehicle(int(comp.sum())),
            "duration_s": _percentiles(ev["duration"][comp]),
            "duration_5_95_s": _percentiles(ev["duration_5_95"][comp]),
            "displacement_m": _percentiles(ev["displacement"][comp]),
            "peak_lat_speed_mps": _percentiles(ev["peak_lat_speed"][comp]),
        },
        "sample_complete": {
            "count": int(samp.sum()),
            "left": int(np.sum(samp & (d > 0))),
            "right": int(np.sum(samp & (d < 0))),
            "by_carriageway": by_cw(samp),
            "per_vehicle": per_vehicle(int(samp.sum())),
        },
    }


def format_stats(s: dict) -> str:
    """A human-readable block of `lane_change_stats` output."""

    def pct(p: dict, unit: str) -> str:
        if p["median"] is None:
            return "n/a"
        return f"median {p['median']:.2f} {unit} (5-95 %: {p['p5']:.2f}-{p['p95']:.2f}, n={p['n']})"

    lc, c, sc = s["lane_changes"], s["complete"], s["sample_complete"]
    lines = [
        f"recordings        {s['recordings']}",
        f"vehicles          {s['vehicles']}",
        f"visibility        {pct(s['visibility_s'], 's')}",
        f"lane changes      {lc['total']} (left {lc['left']}, right {lc['right']}; by carriageway "
        + ", ".join(f"{k}: {v}" for k, v in lc["by_carriageway"].items())
        + f"); {lc['per_vehicle']} per vehicle, {lc['vehicles_changing_share']} of vehicles change",
        f"  complete        {c['count']} (left {c['left']}, right {c['right']}); "
        f"{c['per_vehicle']} per vehicle",
        f"  duration        {pct(c['duration_s'], 's')}  [|v_lat| > {s['threshold_mps']} m/s]",
        f"  duration 5-95   {pct(c['duration_5_95_s'], 's')}",
        f"  displacement    {pct(c['displacement_m'], 'm')}",
        f"  peak v_lat      {pct(c['peak_lat_speed_mps'], 'm/s')}",
        f"  sample-complete {sc['count']} (left {sc['left']}, right {sc['right']}; by carriageway "
        + ", ".join(f"{k}: {v}" for k, v in sc["by_carriageway"].items())
        + f") [{s['history_s']:g} s history, {s['horizon_s']:g} s horizon]",
    ]
    return "\n".join(lines)


def iter_any(path, recordings: set[int] | None = None, **opts: Any) -> Iterable[Recording]:
    """Recordings at `path`: whatever samllm.sources reads (raw sources, converted recordings, a folder of
    converted recordings in name order), with the source's options `opts`."""
    from samllm.sources import open_recordings

    yield from open_recordings(path, recordings, **opts)
