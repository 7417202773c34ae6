"""highD converter: geometry and conventions on hand-made data, and every bad-input error."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from samllm.converters.highd import find_recordings, read_recording
from samllm.errors import SourceError
from tests.highd_fixture import write_tiny


@pytest.fixture()
def tiny(tmp_path):
    return write_tiny(tmp_path / "raw")


def read(prefix):
    return read_recording(find_recordings(prefix)[0])


def rows_of(rec, agent):
    return [r for r in rec.tracks.to_pylist() if r["agent_id"] == agent]


def test_map_frame_geometry_direction_1(tiny):
    rec = read(tiny)
    r = rows_of(rec, 1)[0]
    assert r["frame"] == 1 and r["t"] == 0.0
    assert r["x"] == pytest.approx(102.0)  # 100 + 4/2
    assert r["y"] == pytest.approx(-14.0)  # -(13 + 2/2)
    assert (r["vx"], r["vy"], r["ax"], r["ay"]) == pytest.approx((-30.0, -0.5, 0.1, -0.2))
    assert (r["length"], r["width"]) == (4.0, 2.0)  # highD width is the length along x
    assert r["heading"] == pytest.approx(math.atan2(-0.5, -30.0))
    # Middle lane of three on the upper carriageway; highD's own area number kept.
    assert r["lane_id"] == 2 and r["src_lane_id"] == 3
    assert r["preceding_id"] == 2 and r["dhw"] == 25.0 and r["thw"] == 1.2
    later = rows_of(rec, 1)[1]
    assert later["preceding_id"] is None and later["dhw"] is None and later["ttc"] is None
    assert later["t"] == pytest.approx(0.04)


def test_map_frame_geometry_direction_2(tiny):
    rec = read(tiny)
    r = rows_of(rec, 2)[0]
    assert r["frame"] == 3 and r["t"] == pytest.approx(0.08)
    assert (r["x"], r["y"]) == pytest.approx((57.5, -34.25))
    assert r["heading"] == pytest.approx(0.0)
    assert r["lane_id"] == 1  # bottom lane of the lower carriageway = the driver's rightmost
    agents = {a["agent_id"]: a for a in rec.agents.to_pylist()}
    assert agents[2]["class"] == "truck" and agents[2]["driving_direction"] == 2
    assert (agents[2]["length"], agents[2]["width"]) == (15.0, 2.5)
    assert (agents[1]["first_frame"], agents[1]["last_frame"]) == (1, 5)


def test_lanes_numbered_from_the_drivers_right(tiny):
    rec = read(tiny)
    lanes = {(r["carriageway"], r["lane_id"]): r for r in rec.lanes.to_pylist()}
    # Upper carriageway drives towards -x: its rightmost lane is the top one in the image (largest map y).
    assert lanes[(1, 1)]["right_marking_y"][0] == pytest.approx(-8.5)
    assert lanes[(1, 1)]["left_marking_y"][0] == pytest.approx(-12.5)
    assert lanes[(1, 3)]["left_marking_y"][0] == pytest.approx(-20.5)  # next to the median
    assert lanes[(1, 1)]["travel_direction"] == -1
    # Lower carriageway drives towards +x: rightmost lane is the bottom one (lowest map y).
    assert lanes[(2, 1)]["right_marking_y"][0] == pytest.approx(-36.0)
    assert lanes[(2, 3)]["left_marking_y"][0] == pytest.approx(-24.0)
    assert all(r["width"] == pytest.approx(4.0) for r in lanes.values())


def test_tracks_sorted_by_frame_then_agent(tiny):
    rec = read(tiny)
    keys = list(
        zip(rec.tracks.column("frame").to_pylist(), rec.tracks.column("agent_id").to_pylist(), strict=True)
    )
    assert keys == sorted(keys) and len(keys) == 10
    assert rec.meta["num_frames"] == 7 and rec.meta["duration"] == pytest.approx(0.24)
    assert rec.meta["speed_limit"] == pytest.approx(33.33) and rec.meta["location_id"] == 2


def test_lane_changes_left_increase_lane_id(synthetic_recording):
    rec = synthetic_recording
    agents = rec.agents.to_pylist()
    changed = [a for a in agents if a["num_lane_changes"] == 1]
    assert len(changed) >= 5
    assert {a["driving_direction"] for a in changed} == {1, 2}
    t = rec.tracks
    for a in changed:
        rows = [r for r in t.to_pylist() if r["agent_id"] == a["agent_id"]]
        first, last = rows[0], rows[-1]
        travel = 1 if a["driving_direction"] == 2 else -1
        dy_left = (last["y"] - first["y"]) * travel  # displacement towards the driver's left
        assert np.sign(last["lane_id"] - first["lane_id"]) == np.sign(dy_left)
        assert abs(dy_left) == pytest.approx(3.75, abs=0.02)
    # highD's own laneId agrees with the geometric lane everywhere (synthetic data is self-consistent).
    src = np.array(t.column("src_lane_id").to_pylist())
    lane = np.array(t.column("lane_id").to_pylist())
    direction = {a["agent_id"]: a["driving_direction"] for a in agents}
    dirs = np.array([direction[i] for i in t.column("agent_id").to_pylist()])
    expected = np.where(dirs == 1, src - 1, 9 - src)  # upper areas 2-4 -> lanes 1-3; lower 6-8 -> 3-1
    assert (expected == lane).all()


# --- bad input: each gets a clear error naming file, line and column ----------------------------------------


def edit(path, old, new, count=1):
    text = path.read_text()
    assert old in text, f"fixture does not contain {old!r}"
    path.write_text(text.replace(old, new, count))


def set_cell(path, line_index, column_index, value):
    """Replace one cell of a CSV file (line_index 0 is the header)."""
    lines = path.read_text().splitlines()
    cells = lines[line_index].split(",")
    cells[column_index] = value
    lines[line_index] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def expect_error(prefix, *fragments, line=None, column=None, file_suffix=None):
    with pytest.raises(SourceError) as info:
        read(prefix)
    err = info.value
    msg = str(err)
    for frag in fragments:
        assert frag in msg, msg
    if line is not None:
        assert err.line == line, msg
    if column is not None:
        assert err.column == column, msg
    if file_suffix is not None:
        assert err.path.endswith(file_suffix), msg
    return err


def test_missing_file(tiny):
    (tiny.parent / "07_tracksMeta.csv").unlink()
    expect_error(tiny, "file not found", file_suffix="07_tracksMeta.csv")


def test_missing_or_renamed_column(tiny):
    edit(tiny.parent / "07_tracks.csv", "xVelocity", "xVel")
    expect_error(tiny, "missing column(s) xVelocity", line=1, file_suffix="07_tracks.csv")


def test_non_numeric_cell(tiny):
    set_cell(tiny.parent / "07_tracks.csv", 3, 6, "fast")
    expect_error(tiny, "'fast' is not a number", line=4, column="xVelocity")


def test_non_integer_id(tiny):
    set_cell(tiny.parent / "07_tracks.csv", 7, 1, "2.5")
    expect_error(tiny, "'2.5' is not an integer", line=8, column="id")


def test_empty_cell(tiny):
    set_cell(tiny.parent / "07_tracks.csv", 2, 3, "")
    expect_error(tiny, "empty cell", line=3, column="y")


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_nan_and_inf(tiny, value):
    set_cell(tiny.parent / "07_tracks.csv", 5, 2, value)
    expect_error(tiny, "not a finite number", line=6, column="x")


def test_duplicate_frame_and_id(tiny):
    p = tiny.parent / "07_tracks.csv"
    lines = p.read_text().splitlines()
    lines.insert(3, lines[2])  # repeat data row 2 (frame 2 of vehicle 1) as line 4
    p.write_text("\n".join(lines) + "\n")
    expect_error(tiny, "duplicate row for frame 2 and id 1", line=4, column="frame")


def test_gap_in_track(tiny):
    p = tiny.parent / "07_tracks.csv"
    lines = p.read_text().splitlines()
    del lines[3]  # vehicle 1 loses frame 3
    p.write_text("\n".join(lines) + "\n")
    expect_error(tiny, "track 1 jumps from frame 2 to 4", line=4, column="frame")


def test_tracks_meta_num_frames_disagrees(tiny):
    edit(tiny.parent / "07_tracksMeta.csv", "1,4.0,2.0,1,5,5,", "1,4.0,2.0,1,5,6,")
    expect_error(tiny, "numFrames is 6 but 07_tracks.csv has 5", line=2, column="numFrames")


def test_tracks_meta_driving_direction_disagrees(tiny):
    edit(tiny.parent / "07_tracksMeta.csv", ",Truck,2,", ",Truck,1,")
    expect_error(tiny, "drivingDirection 1 but its mean xVelocity", line=3, column="drivingDirection")


def test_recording_meta_class_counts_disagree(tiny):
    edit(tiny.parent / "07_tracksMeta.csv", ",Truck,2,", ",Car,2,")
    expect_error(
        tiny, "numCars is 1 but tracksMeta has 2", column="numCars", file_suffix="07_recordingMeta.csv"
    )


def test_unknown_class(tiny):
    edit(tiny.parent / "07_tracksMeta.csv", ",Truck,2,", ",Spaceship,2,")
    expect_error(tiny, "unknown class 'Spaceship'", line=3, column="class")


def test_track_missing_from_meta(tiny):
    p = tiny.parent / "07_tracksMeta.csv"
    lines = p.read_text().splitlines()
    p.write_text("\n".join(lines[:2]) + "\n")
    expect_error(tiny, "track 2 is in 07_tracks.csv but not in this file")


@pytest.mark.parametrize("markings", ["8.5;abc;16.5", "8.5", "12.5;8.5;16.5"])
def test_unparsable_lane_markings(tiny, markings):
    edit(tiny.parent / "07_recordingMeta.csv", "8.50;12.50;16.50;20.50", markings)
    expect_error(tiny, "lane markings", line=2, column="upperLaneMarkings")


def test_empty_file(tiny):
    (tiny.parent / "07_tracks.csv").write_text("")
    expect_error(tiny, "file is empty", file_suffix="07_tracks.csv")


def test_header_only_file(tiny):
    p = tiny.parent / "07_tracks.csv"
    p.write_text(p.read_text().splitlines()[0] + "\n")
    expect_error(tiny, "no data rows")


def test_truncated_file(tiny):
    p = tiny.parent / "07_tracks.csv"
    data = p.read_bytes()
    p.write_bytes(data[: len(data) - 30])  # cut inside the last line
    expect_error(tiny, "truncated or ragged line", line=11)


def test_gzip_recording_reads_the_same(tiny, tmp_path):
    import gzip

    gz = tmp_path / "gz"
    gz.mkdir()
    for f in tiny.parent.iterdir():
        with open(f, "rb") as src, gzip.open(gz / (f.name + ".gz"), "wb") as dst:
            shutil.copyfileobj(src, dst)
    a, b = read(tiny), read(gz / "07")
    assert a.tracks.equals(b.tracks) and a.agents.equals(b.agents)


def test_find_recordings_selection(tmp_path):
    from samllm.synthetic import write_synthetic_highd

    for rid in (1, 2, 3):
        write_synthetic_highd(tmp_path, recording_id=rid, num_vehicles=3, num_frames=200, seed=rid)
    assert [f.recording_id for f in find_recordings(tmp_path)] == ["01", "02", "03"]
    assert [f.recording_id for f in find_recordings(tmp_path, {1, 3})] == ["01", "03"]
    with pytest.raises(SourceError, match="recording\\(s\\) 9 not found"):
        find_recordings(tmp_path, {9})
    with pytest.raises(SourceError, match="no highD recording"):
        find_recordings(tmp_path / "nothing" if (tmp_path / "nothing").mkdir() is None else tmp_path)
