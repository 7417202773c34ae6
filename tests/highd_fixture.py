"""Hand-made highD recordings for tests: every number is written here, so expected values are exact."""

from __future__ import annotations

from pathlib import Path

from samllm.synthetic import RECORDING_META_HEADER, TRACKS_HEADER, TRACKS_META_HEADER

UPPER = "8.50;12.50;16.50;20.50"
LOWER = "24.00;28.00;32.00;36.00"


def tracks_row(frame, vid, x, y, w, h, vx, vy, ax=0.0, ay=0.0, lane=3, preceding=0, dhw=0.0):
    return (
        f"{frame},{vid},{x},{y},{w},{h},{vx},{vy},{ax},{ay},100.0,50.0,{dhw},{0.0 if not preceding else 1.2},"
        f"{0.0 if not preceding else 9.5},{0.0 if not preceding else -30.0},{preceding},0,0,0,0,0,0,0,{lane}"
    )


def write_tiny(outdir: Path, rid: str = "07") -> Path:
    """Two vehicles, 5 frames each at 25 Hz.

    Vehicle 1 (car, direction 1, upper carriageway, drives towards -x): upper-left corner (100, 13.0), box
    4.0 m long (highD `width`) and 2.0 m wide (`height`); centre image y = 14.0, i.e. between markings 12.5
    and 16.5 = image lane area 3 = the middle lane of the upper carriageway. yVelocity +0.5 (image down =
    towards the median = the driver's LEFT for direction 1).
    Vehicle 2 (truck, direction 2, lower carriageway, towards +x): corner (50, 33.0), 15 x 2.5 m; centre
    image y 34.25, between 32 and 36 = the bottom lane = its rightmost lane. It follows nobody; vehicle 1 has
    a preceding vehicle id 2 in frame 1 only (as a neighbour-column check, not a geometric truth).
    """
    outdir.mkdir(parents=True, exist_ok=True)
    rows = [TRACKS_HEADER]
    for k in range(5):
        rows.append(
            tracks_row(
                1 + k,
                1,
                round(100.0 - 1.2 * k, 2),
                13.0,
                4.0,
                2.0,
                -30.0,
                0.5,
                0.1,
                0.2,
                lane=3,
                preceding=2 if k == 0 else 0,
                dhw=25.0 if k == 0 else 0.0,
            )
        )
    for k in range(5):
        rows.append(tracks_row(3 + k, 2, round(50.0 + 1.0 * k, 2), 33.0, 15.0, 2.5, 25.0, 0.0, lane=8))
    (outdir / f"{rid}_tracks.csv").write_text("\n".join(rows) + "\n")
    meta = [
        TRACKS_META_HEADER,
        "1,4.0,2.0,1,5,5,Car,1,4.8,-30.0,-30.0,-30.0,25.0,1.2,9.5,0",
        "2,15.0,2.5,3,7,5,Truck,2,4.0,25.0,25.0,25.0,-1,-1,-1,0",
    ]
    (outdir / f"{rid}_tracksMeta.csv").write_text("\n".join(meta) + "\n")
    rec = [RECORDING_META_HEADER, f"7,25,2,33.33,09.2017,Tue,08:38,0.28,8.8,0.4,2,1,1,{UPPER},{LOWER}"]
    (outdir / f"{rid}_recordingMeta.csv").write_text("\n".join(rec) + "\n")
    return outdir / rid
