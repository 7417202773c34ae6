"""Bugs that real recordings showed: history aliasing into another vehicle's track, recordings with no
samples, one-carriageway highD files, and validator findings that are lane-assignment artefacts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from samllm.cli.main import main
from samllm.converters import highd
from samllm.samples.build import build_recording_samples
from samllm.samples.make import make_samples
from samllm.samples.tracks import TrackIndex
from samllm.synthetic import RECORDING_META_HEADER, TRACKS_HEADER, TRACKS_META_HEADER
from tests.highd_fixture import LOWER, UPPER, tracks_row


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


def _write(
    outdir: Path, rid: str, tracks: list[str], metas: list[str], upper: str = UPPER, lower: str = LOWER
) -> Path:
    """A highD recording from tracks and tracksMeta rows (all vehicles cars)."""
    outdir.mkdir(parents=True, exist_ok=True)
    (outdir / f"{rid}_tracks.csv").write_text("\n".join([TRACKS_HEADER, *tracks]) + "\n")
    (outdir / f"{rid}_tracksMeta.csv").write_text("\n".join([TRACKS_META_HEADER, *metas]) + "\n")
    rec = [
        RECORDING_META_HEADER,
        f"{int(rid)},25,2,33.33,09.2017,Tue,08:38,0.28,8.8,0.4,{len(metas)},{len(metas)},0,{upper},{lower}",
    ]
    (outdir / f"{rid}_recordingMeta.csv").write_text("\n".join(rec) + "\n")
    return outdir / rid


def write_early_changer(outdir: Path, rid: str = "05") -> Path:
    """Vehicle 2 is present from frame 1 and changes lanes left at t = 1.0 s (frame 26): its 2 s history
    starts before the recording. Vehicle 1 (the previous id) drives on the other carriageway from frame 100
    to the last frame 200, so a lookup of vehicle 2 at a frame before 1 can alias onto vehicle 1's rows.

    Vehicle 2 (lower carriageway, towards +x, 4 x 2 m): centre image y 34.0 (lane 1, between markings 32 and
    36) moving up 0.08 m per frame (yVelocity -2 m/s) for 50 frames to 30.0 (lane 2), crossing y = 32 at
    frame 26. Vehicle 1 (upper carriageway, towards -x): centre image y 14.0.
    """
    tracks = []
    for k in range(101):  # vehicle 1: frames 100..200
        tracks.append(tracks_row(100 + k, 1, round(300.0 - 1.2 * k, 2), 13.0, 4.0, 2.0, -30.0, 0.0, lane=3))
    for k in range(200):  # vehicle 2: frames 1..200
        yc = 34.0 - 0.08 * min(k, 50)
        vy = -2.0 if k < 50 else 0.0
        tracks.append(
            tracks_row(1 + k, 2, round(10.0 + 1.0 * k, 2), round(yc - 1.0, 2), 4.0, 2.0, 25.0, vy, lane=7)
        )
    tracks.sort(key=lambda r: (int(r.split(",")[0]), int(r.split(",")[1])))
    metas = [
        "1,4.0,2.0,100,200,101,Car,1,3.6,-30.0,-30.0,-30.0,-1,-1,-1,0",
        "2,4.0,2.0,1,200,200,Car,2,5.0,25.0,25.0,25.0,-1,-1,-1,1",
    ]
    return _write(outdir, rid, tracks, metas)


def test_history_before_a_tracks_first_frame_is_dropped_not_aliased(tmp_path):
    rec = highd.read_recording(highd.find_recordings(write_early_changer(tmp_path / "raw"))[0])
    index = TrackIndex(rec)
    # The lookup itself: vehicle 2 at frame -24 (before the recording) must not be found.
    apos, known = index.agent_pos(np.array([2]))
    assert known.all()
    _row, found = index.rows(apos, np.array([-24]))
    assert not found.any()
    s = make_samples(rec, np.array([2]), np.array([1.0]), True)
    assert s.column("drop_reason").to_pylist() == ["history_outside_track"]
    table, stats = build_recording_samples(rec)
    assert table.num_rows == 0
    assert stats["dropped"].get("lane_change:history_outside_track") == 1


def test_every_index_lookup_stays_on_its_own_vehicle(synthetic_recording):
    index = TrackIndex(synthetic_recording)
    apos = np.arange(len(index.agent_ids))
    first = synthetic_recording.agents.column("first_frame").to_numpy()
    last = synthetic_recording.agents.column("last_frame").to_numpy()
    for frames in (
        first - 1,
        last + 1,
        first - 60,
        last + 60,
        np.full(len(apos), -5),
        np.full(len(apos), 10**6),
    ):
        _row, found = index.rows(apos, frames)
        assert not found.any()
    row, found = index.rows(apos, first)
    assert found.all() and (index.agent[row] == index.agent_ids).all()
    # Neighbour lookups of a target at a frame outside its track give no neighbours.
    from samllm.samples.neighbours import neighbour_slots

    nb = neighbour_slots(index, index.agent_ids, first - 1, np.zeros(len(apos)))
    assert all((nb[f"{s}_id"] < 0).all() for s in ("ahead", "behind", "left", "right"))


def test_dataset_and_replay_of_a_recording_with_no_samples(tmp_path, capsys):
    raw = write_early_changer(tmp_path / "raw")
    out = tmp_path / "ds"
    assert run("dataset", str(raw), str(out)) == 0
    table = pq.read_table(out / "samples.parquet")
    assert table.num_rows == 0 and "sample_id" in table.column_names
    assert "0 samples" in capsys.readouterr().out
    assert (out / "jsonl" / "sam" / "train.jsonl").read_text() == ""
    rep = tmp_path / "rep.mcap"
    assert run("replay", str(raw), str(rep), "--predictor", "cv") == 0
    assert rep.is_file()
    assert run("evaluate", str(rep), "--out", str(tmp_path / "ev")) in (0, 2)


def test_a_recording_without_samples_among_others(tmp_path, synthetic_prefix):
    import shutil

    raw = tmp_path / "raw"
    write_early_changer(raw)
    for p in synthetic_prefix.parent.glob(f"{synthetic_prefix.name}_*"):
        shutil.copy(p, raw / p.name)
    out = tmp_path / "ds"
    assert run("dataset", str(raw), str(out)) == 0
    table = pq.read_table(out / "samples.parquet")
    assert set(table.column("recording_id").to_pylist()) == {"01"}


def write_one_carriageway(outdir: Path, rid: str = "06") -> Path:
    """A single-direction camera: empty upperLaneMarkings, vehicles on the lower carriageway only."""
    tracks = []
    for k in range(300):
        tracks.append(tracks_row(1 + k, 1, round(10.0 + 1.0 * k, 2), 33.0, 4.0, 2.0, 25.0, 0.0, lane=3))
        tracks.append(tracks_row(1 + k, 2, round(50.0 + 0.9 * k, 2), 29.0, 4.0, 2.0, 22.5, 0.0, lane=2))
    metas = [
        "1,4.0,2.0,1,300,300,Car,2,3.6,25.0,25.0,25.0,-1,-1,-1,0",
        "2,4.0,2.0,1,300,300,Car,2,3.6,22.5,22.5,22.5,-1,-1,-1,0",
    ]
    return _write(outdir, rid, tracks, metas, upper="")


def test_one_carriageway_highd_recording_is_accepted(tmp_path):
    prefix = write_one_carriageway(tmp_path / "raw")
    rec = highd.read_recording(highd.find_recordings(prefix)[0])
    lanes = rec.lanes.to_pylist()
    assert {r["carriageway"] for r in lanes} == {2}
    assert len(lanes) == 3
    lane = rec.tracks.column("lane_id").to_numpy()
    agent = rec.tracks.column("agent_id").to_numpy()
    # Image y centre 34 lies between markings 32 and 36: lane 1; centre 30 between 28 and 32: lane 2.
    assert set(lane[agent == 1]) == {1} and set(lane[agent == 2]) == {2}
    out = tmp_path / "conv"
    assert run("convert", str(prefix), str(out)) == 0
    assert run("info", str(out / "06.mcap"), "--check") == 0


def test_one_carriageway_refuses_a_vehicle_on_the_missing_one(tmp_path):
    prefix = write_one_carriageway(tmp_path / "raw")
    text = (prefix.parent / "06_recordingMeta.csv").read_text().replace(f",,{LOWER}", f",{UPPER},")
    (prefix.parent / "06_recordingMeta.csv").write_text(text)
    with pytest.raises(highd.SourceError, match="06_tracksMeta.csv:2.*no lowerLaneMarkings"):
        highd.read_recording(highd.find_recordings(prefix)[0])


def test_both_carriageways_empty_is_an_error(tmp_path):
    prefix = write_one_carriageway(tmp_path / "raw")
    text = (prefix.parent / "06_recordingMeta.csv").read_text().replace(LOWER, "")
    (prefix.parent / "06_recordingMeta.csv").write_text(text)
    with pytest.raises(highd.SourceError, match="lane markings"):
        highd.read_recording(highd.find_recordings(prefix)[0])


def write_marking_rider(outdir: Path, rid: str = "08", intersect: bool = False) -> Path:
    """Vehicle 1 rides the marking y = 32 between lanes 1 and 2 of the lower carriageway (centre image y
    31.9: lane 2 by its centre); vehicle 2 drives in lane 2 beside it, 2.1 m further up (centre 29.8), so
    the boxes overlap along the road but not across it. With `intersect`, vehicle 2 is 1.5 m from vehicle 1
    instead (centre 30.4, less than the 2 m of width): the boxes intersect, which is impossible."""
    y2 = 30.4 if intersect else 29.8
    tracks = []
    for k in range(60):
        row = tracks_row(
            1 + k, 1, round(10.0 + 1.0 * k, 2), 30.9, 4.0, 2.0, 25.0, 0.0, lane=2, preceding=2, dhw=-1.0
        )
        fields = row.split(",")
        fields[15] = "25.0"  # precedingXVelocity: vehicle 2's speed
        tracks.append(",".join(fields))
        tracks.append(
            tracks_row(1 + k, 2, round(11.0 + 1.0 * k, 2), round(y2 - 1.0, 2), 4.0, 2.0, 25.0, 0.0, lane=2)
        )
    metas = [
        "1,4.0,2.0,1,60,60,Car,2,2.4,25.0,25.0,25.0,-1,-1,-1,0",
        "2,4.0,2.0,1,60,60,Car,2,2.4,25.0,25.0,25.0,-1,-1,-1,0",
    ]
    return _write(outdir, rid, tracks, metas)


def test_a_vehicle_riding_a_marking_is_a_warning_not_an_error(tmp_path, capsys):
    from samllm.converters.highd_check import inspect_highd

    prefix = write_marking_rider(tmp_path / "raw")
    res = inspect_highd(prefix)
    assert res.errors == []
    joined = "\n".join(res.warnings)
    assert "side by side" in joined and "tracks.dhw: 60 negative gap(s)" in joined
    assert run("info", str(prefix), "--check") == 0
    assert "warning(s)" in capsys.readouterr().out


def test_boxes_intersecting_in_2d_are_an_error(tmp_path, capsys):
    from samllm.converters.highd_check import inspect_highd

    prefix = write_marking_rider(tmp_path / "raw", intersect=True)
    res = inspect_highd(prefix)
    assert len(res.errors) == 1 and "08: tracks: 60 pair(s) of boxes intersect" in res.errors[0]
    assert run("info", str(prefix), "--check") == 1
