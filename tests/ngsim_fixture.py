"""Hand-written NGSIM trajectory files for tests, from the published column definitions (feet, ft/s, 10 Hz,
Local_Y the front of the vehicle, Local_X the lateral centre of its front from the left edge, Lane_ID 1 the
left-most lane). Every number is written here, so expected values are exact.

The road: mainline lanes 1, 2, 3 with their vehicles at Local_X 6, 18 and 30 ft (markings estimated midway:
12 and 24 ft, outer edges 0 and 36 ft) and US-101's auxiliary lane 6 at 42 ft.
"""

from __future__ import annotations

from pathlib import Path

from samllm.converters.ngsim_layout import EXTRA_COLUMNS, NAMES

#: Global_Time of Frame_ID 0 (ms since the epoch): 2005-06-15 07:50:00 in Los Angeles (PDT).
T0_MS = 1118847000000
FIRST_FRAME = 10
N_FRAMES = 20


def row(
    vid, frame, x, y, length=15.0, width=6.0, cls=2, vel=50.0, acc=0.0, lane=2, prec=0, foll=0, sh=0.0, th=0.0
):
    """One row as a dict of the 18 columns (Global_X/Y are offsets of the local ones: not read)."""
    values = [
        vid,
        frame,
        N_FRAMES,
        T0_MS + frame * 100,
        x,
        y,
        6451000.0 + x,
        1873000.0 + y,
        length,
        width,
        cls,
    ]
    values += [vel, acc, lane, prec, foll, sh, th]
    return dict(zip(NAMES, values, strict=True))


def base_rows(t0_ms: int = T0_MS) -> list[dict]:
    """Six vehicles over frames 10..29.

    1: car in lane 2 (Local_X 18), Local_Y 100 + 5k ft (50 ft/s), 15 x 6 ft; its leader is 2 at 80 ft, 1.6 s.
    2: truck ahead of 1 in lane 2, Local_Y 200 + 4k ft, 40 x 8.5 ft, accelerating 2 ft/s^2.
    3: car changing from lane 3 to lane 2: Local_X 30 - 0.7k, so it crosses the marking at 24 ft at
       k = 6 / 0.7 = 8.571 (between frames 18 and 19); NGSIM's Lane_ID switches 3 -> 2 at k = 9 (23.7 ft).
    4: motorcycle on the auxiliary lane 6 (Local_X 42).
    5: v_Class 9 (not a published code) in lane 1, Local_Y 20 + 5k.
    6: car in lane 3 (Local_X 30), Local_Y 300 + 5k: lane 3's median stays 30 ft.
    """
    out = []
    for k in range(N_FRAMES):
        f = FIRST_FRAME + k
        out.append(row(1, f, 18.0, 100.0 + 5 * k, prec=2, sh=80.0, th=1.6))
        out.append(row(2, f, 18.0, 200.0 + 4 * k, length=40.0, width=8.5, cls=3, vel=40.0, acc=2.0, foll=1))
        x3 = round(30.0 - 0.7 * k, 3)
        out.append(row(3, f, x3, 50.0 + 5 * k, lane=3 if k <= 8 else 2))
        out.append(row(4, f, 42.0, 150.0 + 6 * k, length=7.0, width=3.0, cls=1, vel=60.0, lane=6))
        out.append(row(5, f, 6.0, 20.0 + 5 * k, lane=1, cls=9))
        out.append(row(6, f, 30.0, 300.0 + 5 * k, lane=3))
    for r in out:
        r["Global_Time"] += t0_ms - T0_MS
    return out


def _cell(v) -> str:
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def write_txt(path: Path, rows: list[dict]) -> Path:
    """The original layout: no header, cells right-aligned and separated by runs of spaces."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["".join(f"{_cell(r[c]):>14}" for c in NAMES) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_csv(path: Path, rows: list[dict], location: str | None = None) -> Path:
    """The CSV export: a header; with `location`, the combined export's extra columns (Location filled,
    the zone and movement columns as the freeway files have them)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = list(NAMES) + (list(EXTRA_COLUMNS) if location else [])
    lines = [",".join(cols)]
    for r in rows:
        cells = [_cell(r[c]) for c in NAMES]
        if location:
            cells += [r.get("Location", location), "", "", "", "", "", ""]
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def traffic_rows(frames: int = 400, per_lane: int = 6, t0_ms: int = T0_MS) -> list[dict]:
    """Forty seconds of traffic on lanes 1-3 (Local_X 6, 18, 30 ft), every vehicle at 50 ft/s, 100 ft apart
    in its lane (lanes 1 and 3 offset by 50 ft from lane 2); every other lane-2 vehicle moves into lane 1 or
    3 over 3 s from frame 200, into the middle of the gap between two vehicles there. Lane_ID follows
    Local_X (0-12 ft lane 1, 12-24 ft lane 2, 24-36 ft lane 3)."""
    out, vid = [], 0
    for lane, x in ((1, 6.0), (2, 18.0), (3, 30.0)):
        for j in range(per_lane):
            vid += 1
            y0 = j * 100.0 + (0.0 if lane == 2 else 50.0)
            target = (6.0 if j % 4 == 0 else 30.0) if lane == 2 and j % 2 == 0 else x
            for k in range(frames):
                xk = round(x + (target - x) * min(max((k - 200) / 30.0, 0.0), 1.0), 3)
                r = row(vid, FIRST_FRAME + k, xk, y0 + 5 * k, lane=int(xk // 12) + 1)
                r["Global_Time"] += t0_ms - T0_MS
                out.append(r)
    return out
