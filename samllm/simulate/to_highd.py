"""Raw SUMO states -> the three highD tables (tracks, tracksMeta, recordingMeta) as numpy columns.

What is done to SUMO's output, and why:
- SUMO reports the front-bumper centre; highD the upper-left corner of an axis-aligned box. The body
  centre is the front minus half a length along the heading, then image x = x - x0, image y = y0 - y.
- Lateral position is smoothed with a Gaussian of `LATERAL_SMOOTHING` s before yVelocity and
  yAcceleration are taken from it: SUMO's sublane model moves at a constant lateral speed that starts and
  stops within one step, and the position jumps ~1 cm when a vehicle crosses a lane boundary; both would
  otherwise show as one-frame spikes in lateral speed and acceleration.
- With `SimConfig.position_noise`, smooth time-correlated noise (`samllm.simulate.noise`) is added to the
  box position (x and y) before the window and lanes are applied, as a camera tracker's boxes jitter;
  velocities and accelerations are SUMO's (noise-free). The noise is limited near lane markings and
  between close vehicles, so lane ids (hence lane changes) are the noise-free ones and no two boxes
  intersect.
- A track is the contiguous span of frames in which the whole box lies inside the visible window.
- Rows in which two vehicles of the same lane overlap along the road (SUMO's sublane model occasionally
  lets vehicles share a lane side by side, a negative bumper gap; highD has none) are resolved by ending
  the later-entering vehicle's track before the first such frame (counted in `shared_lane_cuts`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from samllm.converters import highd_layout as layout
from samllm.errors import SamllmError
from samllm.simulate.config import SimConfig
from samllm.simulate.demand import VehicleType
from samllm.simulate.neighbours import EPS, neighbours
from samllm.simulate.network import Geometry
from samllm.simulate.noise import NOISE_STREAM, per_vehicle_noise, shape_noise
from samllm.simulate.sumo_run import RawStates, is_westbound

LATERAL_SMOOTHING = 0.2  # s, standard deviation of the Gaussian applied to the lateral position


@dataclass
class HighDTables:
    """Columns of the three highD files, named and ordered as highD writes them (tracks by id, frame)."""

    tracks: dict[str, np.ndarray]
    tracks_meta: dict[str, np.ndarray]
    recording_meta: dict[str, object]
    shared_lane_cuts: int


def _segments(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of runs of equal values in a sorted array."""
    if not len(keys):
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    ends = np.r_[starts[1:], len(keys)]
    return starts, ends


def _smooth_per_track(
    values: np.ndarray, starts: np.ndarray, ends: np.ndarray, sigma_frames: float
) -> np.ndarray:
    out = np.empty_like(values)
    for a, b in zip(starts, ends, strict=True):  # per vehicle, not per row
        out[a:b] = gaussian_filter1d(values[a:b], sigma_frames, mode="nearest") if b - a > 1 else values[a:b]
    return out


def _gradient_per_track(values: np.ndarray, starts: np.ndarray, ends: np.ndarray, dt: float) -> np.ndarray:
    out = np.zeros_like(values)
    for a, b in zip(starts, ends, strict=True):
        if b - a > 1:
            out[a:b] = np.gradient(values[a:b], dt)
    return out


def build(raw: RawStates, types: dict[str, VehicleType], geom: Geometry, cfg: SimConfig) -> HighDTables:
    """The highD tables of one simulated recording (values rounded to cm as highD writes them)."""
    vtypes = [types[v] for v in raw.vehicle_ids]
    b = _body_states(raw, vtypes, geom, cfg)
    rows = _visible_rows(b, geom, cfg)
    b = {k: v[rows] for k, v in b.items()}
    x_csv = _r(b["xc"] - b["length"] / 2)
    y_csv = _r(geom.y0 - b["y_pos"] - b["width"] / 2)
    y_centre = y_csv + b["width"] / 2  # the converter's centre, from the written (rounded) values
    lane = geom.lane_id(b["direction"], y_centre)
    cols = {
        "veh": b["veh"],
        "frame": b["frame"],
        "direction": b["direction"],
        "x": x_csv,
        "y": y_csv,
        "width": b["length"],
        "height": b["width"],
        "xVelocity": _r(b["vx"]),
        "yVelocity": _r(-b["vy"]),
        "xAcceleration": _r(b["ax"]),
        "yAcceleration": _r(-b["ay"]),
        "lane": lane,
    }
    keep, cuts = _resolve_shared_lanes(
        cols["frame"], cols["veh"], lane, cols["direction"], x_csv + b["length"] / 2, b["length"]
    )
    sel = np.flatnonzero(keep)
    cols = {k: v[sel] for k, v in cols.items()}
    # highD ids 1..N in order of first appearance (ties: SUMO id order of first collection).
    uveh, first_row = np.unique(cols["veh"], return_index=True)
    rank = np.lexsort((uveh, cols["frame"][first_row]))
    new_id = np.empty(len(uveh), dtype=np.int64)
    new_id[rank] = np.arange(1, len(uveh) + 1)
    cols["id"] = new_id[np.searchsorted(uveh, cols["veh"])]
    order = np.lexsort((cols["frame"], cols["id"]))
    cols = {k: v[order] for k, v in cols.items()}
    tracks = _tracks_columns(cols, geom)
    meta = _tracks_meta(
        tracks,
        cols["direction"],
        vtypes_truck=np.array([t.truck for t in vtypes])[uveh[rank]],
        dt=cfg.step_length,
    )
    rec = _recording_meta(cfg, geom, meta)
    return HighDTables(tracks, meta, rec, cuts)


def _body_states(
    raw: RawStates, vtypes: list[VehicleType], geom: Geometry, cfg: SimConfig
) -> dict[str, np.ndarray]:
    """SUMO's states sorted by (vehicle, frame) as body centres in the window's frame (x image x, y SUMO
    y, m), lateral motion smoothed, velocities (m/s) and accelerations (m/s^2) along SUMO x and y, and
    `y_pos` (the lateral position to write: smoothed, plus the tracking noise when configured)."""
    dt = cfg.step_length
    order = np.lexsort((raw.frame, raw.vehicle))
    veh, frame = raw.vehicle[order], raw.frame[order]
    length = np.array([t.length for t in vtypes])[veh]
    width = np.array([t.width for t in vtypes])[veh]
    direction = np.array([1 if is_westbound(v) else 2 for v in raw.vehicle_ids], dtype=np.int8)[veh]
    rad = np.radians(raw.angle[order])
    hx, hy = np.sin(rad), np.cos(rad)  # SUMO angle: clockwise from north
    xc = raw.x[order] - length / 2 * hx - geom.x0
    yc_sumo = raw.y[order] - length / 2 * hy
    starts, ends = _segments(veh)
    sigma = LATERAL_SMOOTHING / dt
    y_smooth = _smooth_per_track(yc_sumo, starts, ends, sigma)
    vy_sumo = _gradient_per_track(y_smooth, starts, ends, dt)
    ay_sumo = _smooth_per_track(_gradient_per_track(vy_sumo, starts, ends, dt), starts, ends, sigma)
    # Tracking noise goes on the written positions only (velocities stay SUMO's), before the window and
    # lane assignment: as in highD, the box a tracker reports decides where the vehicle is seen and in
    # which lane. It is shaped (`shape_noise`) so that this lane is still the noise-free one: unshaped
    # noise near a marking flips the lane back and forth, i.e. invents lane changes.
    y_pos = y_smooth
    if cfg.position_noise > 0:
        rng = np.random.default_rng([cfg.seed, cfg.recording_id, NOISE_STREAM])
        nx, ny = per_vehicle_noise(rng, starts, ends, cfg.position_noise, cfg.noise_corr_s * cfg.frame_rate)
        markings = np.r_[geom.upper_markings, geom.lower_markings]
        nx, ny = shape_noise(
            nx, ny, cfg.position_noise, frame, direction, xc, length, geom.y0 - y_smooth, width, markings
        )
        xc = xc + nx
        y_pos = y_smooth + ny
    return {
        "veh": veh,
        "frame": frame,
        "direction": direction,
        "length": length,
        "width": width,
        "xc": xc,
        "y_pos": y_pos,
        "vx": raw.speed[order] * hx,
        "vy": vy_sumo,
        "ax": raw.accel[order] * hx,
        "ay": ay_sumo,
    }


def _visible_rows(b: dict[str, np.ndarray], geom: Geometry, cfg: SimConfig) -> np.ndarray:
    """Rows in which the whole box is inside [0, window], each vehicle's first contiguous span only.

    Raises:
        SamllmError: no vehicle reached the window.
    """
    veh, frame, xc, length = b["veh"], b["frame"], b["xc"], b["length"]
    visible = (xc - length / 2 >= 0) & (xc + length / 2 <= geom.window)
    rows = np.flatnonzero(visible)
    if not len(rows):
        raise SamllmError(
            "simulate: no vehicle was inside the visible window during the recording; vehicles need about "
            f"{cfg.window_start / 20:.0f} s to reach it, so lengthen the warm-up or the recording"
        )
    # Guard against SUMO teleports: keep only each vehicle's first contiguous visible span.
    brk = np.r_[False, (veh[rows][1:] == veh[rows][:-1]) & (np.diff(frame[rows]) != 1)]
    new_veh = np.r_[True, veh[rows][1:] != veh[rows][:-1]]
    span = np.cumsum(brk) - np.maximum.accumulate(np.where(new_veh, np.cumsum(brk), 0))
    return rows[span == 0]


def _tracks_columns(cols: dict[str, np.ndarray], geom: Geometry) -> dict[str, np.ndarray]:
    """tracks.csv's columns (named as highD names them) from the box columns, with neighbours and headways."""
    box = {k: cols[k] for k in ("frame", "id", "x", "y", "width", "height")}
    kin = {k: cols[k] for k in ("xVelocity", "yVelocity", "xAcceleration", "yAcceleration")}
    lane, direction = cols["lane"], cols["direction"]
    x_centre = cols["x"] + cols["width"] / 2
    nb = neighbours(cols["frame"], cols["id"], lane, direction, x_centre, cols["width"], cols["xVelocity"])
    front = np.where(direction == 1, x_centre, geom.window - x_centre)
    return {
        **box,
        **kin,
        "frontSightDistance": _r(front),
        "backSightDistance": _r(geom.window - front),
        "dhw": _r(nb["dhw"]),
        "thw": _r(nb["thw"]),
        "ttc": _r(nb["ttc"]),
        "precedingXVelocity": _r(nb["precedingXVelocity"]),
        **{k: nb[k] for k in nb if k.endswith("Id")},
        "laneId": lane,
    }


def _r(v: np.ndarray) -> np.ndarray:
    """Round to cm as highD does; + 0.0 turns -0.0 into 0.0 so no "-0" is written."""
    return np.round(v, 2) + 0.0


def _resolve_shared_lanes(
    frame: np.ndarray,
    veh: np.ndarray,
    lane: np.ndarray,
    direction: np.ndarray,
    x_centre: np.ndarray,
    length: np.ndarray,
) -> tuple[np.ndarray, int]:
    """Rows to keep so that no two boxes in the same lane and frame overlap along the road.

    Of two overlapping vehicles, the one that entered the window later loses the rest of its track
    (from the first overlapping frame on), which keeps every track contiguous.
    """
    keep = np.ones(len(frame), dtype=bool)
    cuts = 0
    first_frame: dict = {}
    for _ in range(10):  # a cut can only remove rows, so this settles in one or two rounds
        idx = np.flatnonzero(keep)
        group = frame[idx].astype(np.int64) * 64 + lane[idx]
        s = x_centre[idx] * np.where(direction[idx] == 1, -1.0, 1.0)
        o = idx[np.lexsort((s, group))]
        g = frame[o].astype(np.int64) * 64 + lane[o]
        so = x_centre[o] * np.where(direction[o] == 1, -1.0, 1.0)
        same = g[1:] == g[:-1]
        overlap = same & ((so[1:] - length[o[1:]] / 2) < (so[:-1] + length[o[:-1]] / 2) - EPS)
        if not overlap.any():
            break
        if not first_frame:
            u, fr = np.unique(veh, return_index=True)
            first_frame = dict(zip(u.tolist(), frame[fr].tolist(), strict=True))
        cut_at: dict[int, int] = {}
        for k in np.flatnonzero(overlap):  # a handful of rows per recording
            a, b = int(veh[o[k]]), int(veh[o[k + 1]])
            later = a if (first_frame[a], a) > (first_frame[b], b) else b
            f = int(frame[o[k]])
            cut_at[later] = min(cut_at.get(later, f), f)
        for v, f in cut_at.items():
            keep &= ~((veh == v) & (frame >= f))
        cuts += len(cut_at)
    return keep, cuts


def _tracks_meta(
    tracks: dict[str, np.ndarray], direction: np.ndarray, vtypes_truck: np.ndarray, dt: float
) -> dict:
    vid = tracks["id"]
    starts, ends = _segments(vid)
    counts = ends - starts
    last = ends - 1
    speed = np.abs(tracks["xVelocity"])
    xc = tracks["x"] + tracks["width"] / 2
    has_pre = tracks["precedingId"] != 0

    def _min_where(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
        v = np.where(mask, values, np.inf)
        m = np.minimum.reduceat(v, starts)
        return np.where(np.isfinite(m), m, -1.0)

    lane = tracks["laneId"]
    change = np.r_[False, (vid[1:] == vid[:-1]) & (lane[1:] != lane[:-1])]
    return {
        "id": vid[starts],
        "width": tracks["width"][starts],
        "height": tracks["height"][starts],
        "initialFrame": tracks["frame"][starts],
        "finalFrame": tracks["frame"][last],
        "numFrames": counts,
        "class": np.where(vtypes_truck, layout.TRUCK, layout.CAR),
        "drivingDirection": direction[starts],
        "traveledDistance": _r(np.abs(xc[last] - xc[starts])),
        "minXVelocity": _r(np.minimum.reduceat(speed, starts)),
        "maxXVelocity": _r(np.maximum.reduceat(speed, starts)),
        "meanXVelocity": _r(np.add.reduceat(speed, starts) / counts),
        "minDHW": _r(_min_where(tracks["dhw"], has_pre)),
        "minTHW": _r(_min_where(tracks["thw"], has_pre & (tracks["thw"] > 0))),
        "minTTC": _r(_min_where(tracks["ttc"], tracks["ttc"] > 0)),
        "numLaneChanges": np.add.reduceat(change.astype(np.int64), starts),
    }


def _recording_meta(cfg: SimConfig, geom: Geometry, meta: dict) -> dict:
    trucks = int(np.sum(meta["class"] == layout.TRUCK))
    return {
        "id": cfg.recording_id,
        "frameRate": cfg.frame_rate,
        "locationId": 0,  # 0 = simulated (highD's real locations are 1-6)
        "speedLimit": round(cfg.speed_limit, 2) if cfg.speed_limit_signed else layout.NO_SPEED_LIMIT,
        "month": "",
        "weekDay": "",
        "startTime": "",
        "duration": round(cfg.num_frames / cfg.frame_rate, 2),
        "totalDrivenDistance": round(float(np.sum(meta["traveledDistance"])), 2),
        "totalDrivenTime": round(float(np.sum(meta["numFrames"])) / cfg.frame_rate, 2),
        "numVehicles": len(meta["id"]),
        "numCars": len(meta["id"]) - trucks,
        "numTrucks": trucks,
        "upperLaneMarkings": layout.MARKING_SEPARATOR.join(f"{v:.2f}" for v in geom.upper_markings),
        "lowerLaneMarkings": layout.MARKING_SEPARATOR.join(f"{v:.2f}" for v in geom.lower_markings),
    }
