"""A deterministic kinematic highD-format recording generator for tests and benchmarks.

Not a traffic simulator (see `samllm simulate` for SUMO-based recordings): vehicles drive at constant
speed, some change lane with the classical sinusoidal acceleration profile. Its value is that every number
is known, so tests can check the converter's geometry exactly, and that it makes highD-sized files fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv

from samllm.converters import highd_layout as layout

UPPER = (8.51, 12.26, 16.01, 19.76)
LOWER = (23.26, 27.01, 30.76, 34.51)
TRACKS_HEADER = layout.header(layout.TRACKS_COLUMNS)
TRACKS_META_HEADER = layout.header(layout.TRACKS_META_COLUMNS)
RECORDING_META_HEADER = layout.header(layout.RECORDING_META_COLUMNS)


def write_synthetic_highd(
    outdir: Path,
    recording_id: int = 1,
    num_vehicles: int = 40,
    num_frames: int = 2000,
    frame_rate: float = 25.0,
    road_length: float = 420.0,
    lane_change_share: float = 0.3,
    lane_change_duration: float = 5.0,
    seed: int = 0,
    speed_wave: float = 0.6,
) -> Path:
    """Write `XX_tracks.csv`, `XX_tracksMeta.csv`, `XX_recordingMeta.csv` into `outdir`.

    Vehicles enter at a road end at a random frame, drive at a mean speed (25-40 m/s, trucks 22-25) with a
    slow oscillation of up to `speed_wave` m/s along their lane's centre, and a share of them makes one lane
    change (classical SAM, duration `lane_change_duration` s, to an adjacent lane) in the middle of the road.
    Neighbour columns are 0 (none) and headways 0, as highD writes them when there is no neighbour.

    Returns:
        The prefix path `outdir/XX` (pass it to `samllm convert`).
    """
    rng = np.random.default_rng(seed)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    rid = f"{recording_id:02d}"
    p = _Params(num_frames, frame_rate, road_length, lane_change_share, lane_change_duration, speed_wave)
    # One vehicle after the other from one generator: the draw order fixes every value for a seed.
    vehicles = [_vehicle(rng, vid, p) for vid in range(1, num_vehicles + 1)]
    rows = [r for r, _ in vehicles]
    metas = [m for _, m in vehicles]
    cols = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    _write_csv(outdir / layout.file_name(rid, layout.TRACKS), TRACKS_HEADER, cols)
    meta_cols = {name: [m[i] for m in metas] for i, name in enumerate(layout.TRACKS_META_COLUMNS)}
    _write_csv(outdir / layout.file_name(rid, layout.TRACKS_META), TRACKS_META_HEADER, meta_cols)
    n_trucks = sum(1 for m in metas if m[6] == layout.TRUCK)
    rec = [
        recording_id,
        frame_rate,
        1,
        int(layout.NO_SPEED_LIMIT),
        "09.2017",
        "Tue",
        "08:38",
        round((num_frames - 1) / frame_rate, 2),
        round(sum(m[8] for m in metas), 2),
        round(sum(m[5] for m in metas) / frame_rate, 2),
        len(metas),
        len(metas) - n_trucks,
        n_trucks,
        layout.MARKING_SEPARATOR.join(f"{v:.2f}" for v in UPPER),
        layout.MARKING_SEPARATOR.join(f"{v:.2f}" for v in LOWER),
    ]
    (outdir / layout.file_name(rid, layout.RECORDING_META)).write_text(
        RECORDING_META_HEADER + "\n" + ",".join(str(v) for v in rec) + "\n", encoding="utf-8"
    )
    return outdir / rid


@dataclass(frozen=True)
class _Params:
    """The recording's settings (frames, Hz, m, share, s, m/s) as write_synthetic_highd takes them."""

    num_frames: int
    frame_rate: float
    road_length: float
    lane_change_share: float
    lane_change_duration: float
    speed_wave: float


def _vehicle(rng: np.random.Generator, vid: int, p: _Params) -> tuple[dict[str, np.ndarray], tuple]:
    """One vehicle's tracks.csv columns and tracksMeta row (image frame, as highD writes them)."""
    truck = rng.random() < 0.2
    length = float(np.round(rng.uniform(12, 18) if truck else rng.uniform(3.8, 5.2), 2))
    width = float(np.round(rng.uniform(2.4, 2.6) if truck else rng.uniform(1.7, 2.1), 2))
    direction = int(rng.integers(1, 3))
    speed = float(rng.uniform(22, 25) if truck else rng.uniform(25, 40))
    marks = np.array(UPPER if direction == 1 else LOWER)
    n_lanes = len(marks) - 1
    # Lane index counted from the top of the image (0 = topmost lane of this carriageway).
    lane = int(rng.integers(0, n_lanes))
    n = int(np.ceil((p.road_length + length) / speed * p.frame_rate)) + 1
    start = int(rng.integers(1, max(2, p.num_frames - n)))
    n = min(n, p.num_frames - start + 1)
    t = np.arange(n) * (1.0 / p.frame_rate)
    sign = -1.0 if direction == 1 else 1.0
    x_front0 = p.road_length if direction == 1 else 0.0
    # A slow speed oscillation (amplitude `speed_wave` m/s) so velocities and accelerations are not constant.
    amp, period, phase = p.speed_wave * rng.random(), rng.uniform(8, 20), rng.uniform(0, 2 * np.pi)
    omega = 2 * np.pi / period
    dist = speed * t + amp / omega * (np.cos(phase) - np.cos(omega * t + phase))
    v_long = speed + amp * np.sin(omega * t + phase)
    a_long = amp * omega * np.cos(omega * t + phase)
    xc = x_front0 + sign * (dist - length / 2)
    yc, vy, ay, changes = _lateral(rng, t, marks, lane, p)
    first_lane_id = 2 if direction == 1 else n_lanes + 3  # highD laneId of the top lane of the carriageway
    lane_id = first_lane_id + np.full(n, lane)
    x_csv = np.round(xc - length / 2, 2)
    y_csv = np.round(yc - width / 2, 2)
    if changes:
        # Lane of the centre as written (after rounding); a centre exactly on a marking belongs to the lane
        # above it in the image, as in the converter's rule (the +y side in the map frame).
        lane_id = first_lane_id + np.clip(
            np.searchsorted(marks, y_csv + width / 2, side="left") - 1, 0, n_lanes - 1
        )
    vx = sign * v_long
    frames = start + np.arange(n)
    row = {
        "frame": frames,
        "id": np.full(n, vid),
        "x": x_csv,
        "y": y_csv,
        "width": np.full(n, length),
        "height": np.full(n, width),
        "xVelocity": np.round(vx, 2),
        "yVelocity": np.round(vy, 4),
        "xAcceleration": np.round(sign * a_long, 4),
        "yAcceleration": np.round(ay, 4),
        "frontSightDistance": np.round(np.abs((0 if direction == 1 else p.road_length) - xc), 2),
        "backSightDistance": np.round(np.abs((p.road_length if direction == 1 else 0) - xc), 2),
        **dict.fromkeys(("dhw", "thw", "ttc", "precedingXVelocity"), np.zeros(n)),  # no leader
        **{k: np.zeros(n, dtype=np.int64) for k in layout.NEIGHBOUR_COLUMNS},
        "laneId": lane_id,
    }
    cls = layout.TRUCK if truck else layout.CAR
    traveled, v_min, v_max, v_mean = (round(float(v), 2) for v in (dist[-1], vx.min(), vx.max(), vx.mean()))
    meta = (vid, length, width, int(frames[0]), int(frames[-1]), n, cls, direction, traveled)
    return row, (*meta, v_min, v_max, v_mean, -1, -1, -1, changes)


def _lateral(
    rng: np.random.Generator, t: np.ndarray, marks: np.ndarray, lane: int, p: _Params
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(y (m, image), vy (m/s), ay (m/s^2), lane changes): the lane's centre, or, for a share of vehicles
    long enough in view, one classical-SAM change to an adjacent lane centred in the vehicle's time."""
    n = len(t)
    n_lanes = len(marks) - 1
    centre = (marks[lane] + marks[lane + 1]) / 2
    if not (rng.random() < p.lane_change_share and n > (p.lane_change_duration + 2) * p.frame_rate):
        return np.full(n, centre), np.zeros(n), np.zeros(n), 0
    target = lane + (1 if lane == 0 else -1 if lane == n_lanes - 1 else int(rng.choice([-1, 1])))
    w = (marks[target] + marks[target + 1]) / 2 - centre
    d = p.lane_change_duration
    t0 = (n * (1.0 / p.frame_rate) - d) / 2
    tau = np.clip(t - t0, 0, d)
    inside = (t > t0) & (t < t0 + d)
    yc = centre + w * tau / d - w / (2 * np.pi) * np.sin(2 * np.pi * tau / d)
    vy = np.where(inside, w / d * (1 - np.cos(2 * np.pi * tau / d)), 0.0)
    ay = np.where(inside, 2 * np.pi * w / d**2 * np.sin(2 * np.pi * tau / d), 0.0)
    return yc, vy, ay, 1


def _write_csv(path: Path, header: str, columns: dict) -> None:
    table = pa.table({k: pa.array(np.asarray(v)) for k, v in columns.items()})
    with open(path, "wb") as fh:
        fh.write((header + "\n").encode())
        pcsv.write_csv(table, fh, write_options=pcsv.WriteOptions(include_header=False, quoting_style="none"))
