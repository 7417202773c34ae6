"""NGSIM reader: units and frames on hand-written rows, both file kinds, lanes, each defect, every error."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from samllm.converters.ngsim import NGSIMWarning
from samllm.converters.ngsim_parse import parse_file
from samllm.converters.ngsim_source import NGSIMSource
from samllm.errors import SourceError
from samllm.samples.events import LEFT, detect_lane_changes
from samllm.samples.tracks import TrackIndex
from samllm.validate import check_recording
from tests.ngsim_fixture import FIRST_FRAME, T0_MS, base_rows, row, traffic_rows, write_csv, write_txt

FT = 0.3048
RID = "us-101_20050615_0750"


def read(path, **opts):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NGSIMWarning)
        return list(NGSIMSource().read(path, **opts))


def txt_file(tmp_path, rows=None):
    # the path names the location, as the published folders do (us-101/vehicle-trajectory-data/...)
    return write_txt(tmp_path / "us-101" / "trajectories-0750am-0805am.txt", rows or base_rows())


def rows_of(rec, agent):
    return [r for r in rec.tracks.to_pylist() if r["agent_id"] == agent]


def test_units_and_map_frame_of_each_column(tmp_path):
    (rec,) = read(txt_file(tmp_path))
    assert rec.recording_id == RID and rec.meta["source"] == "NGSIM"
    r = rows_of(rec, 1)[0]
    assert r["frame"] == FIRST_FRAME and r["t"] == 0.0 and rows_of(rec, 1)[1]["t"] == pytest.approx(0.1)
    # Local_Y is the front: the centre is half a length behind it; Local_X grows to the right: y = -Local_X
    assert r["x"] == pytest.approx((100 - 7.5) * FT) and r["y"] == pytest.approx(-18 * FT)
    assert (r["length"], r["width"]) == pytest.approx((15 * FT, 6 * FT))
    assert (r["vx"], r["vy"], r["ax"], r["ay"], r["heading"]) == pytest.approx((50 * FT, 0, 0, 0, 0))
    assert r["preceding_id"] == 2 and r["following_id"] is None
    assert (r["dhw"], r["thw"]) == pytest.approx((80 * FT, 1.6))
    truck = rows_of(rec, 2)[0]
    assert truck["x"] == pytest.approx((200 - 20) * FT) and truck["ax"] == pytest.approx(2 * FT)
    assert truck["dhw"] is None and truck["thw"] is None and truck["following_id"] == 1
    # vehicle 3 moves 0.7 ft a frame towards Local_X 0, i.e. to its left: vy = +7 ft/s
    vy3 = [r["vy"] for r in rows_of(rec, 3)]
    assert vy3 == pytest.approx([7 * FT] * 20)
    assert rows_of(rec, 3)[5]["heading"] == pytest.approx(math.atan2(7 * FT, 50 * FT))
    agents = {a["agent_id"]: a for a in rec.agents.to_pylist()}
    assert [agents[k]["class"] for k in (1, 2, 4, 5)] == ["car", "truck", "motorcycle", "unknown"]
    assert (agents[2]["length"], agents[2]["width"]) == pytest.approx((40 * FT, 8.5 * FT))
    assert (agents[1]["first_frame"], agents[1]["last_frame"], agents[1]["driving_direction"]) == (10, 29, 1)
    m = rec.meta
    assert (m["frame_rate"], m["first_frame"], m["num_frames"], m["duration"]) == (10.0, 10, 20, 1.9)
    assert (m["month"], m["weekday"], m["start_time"]) == ("06.2005", "Wed", "07:50")
    assert m["time_origin_ns"] == (T0_MS + FIRST_FRAME * 100) * 1_000_000 and m["lanes_inferred"] is True


def test_lanes_estimated_and_numbered_from_the_right(tmp_path):
    (rec,) = read(txt_file(tmp_path))
    lanes = {r["lane_id"]: r for r in rec.lanes.to_pylist()}
    # medians 6, 18, 30 ft: markings midway at 12 and 24 ft, outer edges 0 and 36 ft; lane 1 is NGSIM's lane 3
    assert sorted(lanes) == [1, 2, 3]
    assert lanes[1]["right_marking_y"][0] == pytest.approx(-36 * FT)
    assert lanes[1]["left_marking_y"][0] == pytest.approx(-24 * FT)
    assert lanes[3]["left_marking_y"][0] == 0.0 and lanes[3]["travel_direction"] == 1
    assert all(r["width"] == pytest.approx(12 * FT) for r in lanes.values())
    src_to_lane = {(r["src_lane_id"], r["lane_id"]) for r in rec.tracks.to_pylist()}
    assert src_to_lane == {(1, 3), (2, 2), (3, 1), (6, None)}  # the auxiliary lane 6 is no lane
    described = json.loads(rec.extra_metadata["ngsim.lanes"])
    assert {d["src_lane_id"]: d["kind"] for d in described} == {
        1: "mainline",
        2: "mainline",
        3: "mainline",
        6: "auxiliary",
    }


def test_lane_change_crossing_time_at_the_estimated_marking(tmp_path):
    (rec,) = read(txt_file(tmp_path))
    events = detect_lane_changes(TrackIndex(rec))
    assert list(events.agent_id) == [3] and list(events.intention) == [LEFT]
    assert (int(events.from_lane[0]), int(events.to_lane[0])) == (1, 2)
    # Local_X 30 - 0.7k crosses 24 ft at k = 6 / 0.7: frames 18 (k = 8) and 19, t = 0.8 s + 0.4 / 0.7 frame
    assert events.t_ins[0] == pytest.approx(0.8 + (0.4 / 0.7) * 0.1)
    agents = {a["agent_id"]: a["num_lane_changes"] for a in rec.agents.to_pylist()}
    assert agents == {1: 0, 2: 0, 3: 1, 4: 0, 5: 0, 6: 0}


def test_auxiliary_and_ramp_lanes_only_when_asked(tmp_path):
    on_ramp = [row(7, 10 + k, 54.0, 10.0 + 5 * k, lane=7) for k in range(20)]
    path = txt_file(tmp_path, base_rows() + on_ramp)
    (plain,) = read(path)
    assert plain.lanes.num_rows == 3 and {r["lane_id"] for r in rows_of(plain, 7)} == {None}
    (rec,) = read(path, ngsim_aux_lanes=True)
    lanes = {r["lane_id"]: r for r in rec.lanes.to_pylist()}
    # right of the mainline, a lane (12 ft) wide each, in Lane_ID order: 7 is lane 1, 6 lane 2
    assert sorted(lanes) == [1, 2, 3, 4, 5]
    assert (lanes[2]["left_marking_y"][0], lanes[2]["right_marking_y"][0]) == pytest.approx(
        (-36 * FT, -48 * FT)
    )
    assert lanes[1]["right_marking_y"][0] == pytest.approx(-60 * FT)
    assert [{r["lane_id"] for r in rows_of(rec, v)} for v in (7, 4, 6)] == [{1}, {2}, {3}]
    assert check_recording(rec) == [] and check_recording(plain) == []  # what info --check finds


def test_both_file_kinds_give_the_same_recording(tmp_path):
    (a,) = read(txt_file(tmp_path))
    (b,) = read(write_csv(tmp_path / "export.csv", base_rows(), location="us-101"))
    (c,) = read(
        write_csv(tmp_path / "plain.csv", base_rows()), ngsim_location="us-101"
    )  # 18 columns, a header
    for other in (b, c):
        assert a.tracks.equals(other.tracks) and a.agents.equals(other.agents) and a.lanes.equals(other.lanes)
        assert {k: v for k, v in a.meta.items() if k != "source_path"} == {
            k: v for k, v in other.meta.items() if k != "source_path"
        }


def test_duplicated_rows_dropped_and_reported(tmp_path):
    rows = base_rows()
    same = dict(rows[0])  # vehicle 1, frame 10: an exact copy
    other = dict(rows[1], Local_Y=999.0)  # vehicle 2, frame 10 with another position
    with pytest.warns(NGSIMWarning, match=r"2 duplicated row\(s\) dropped \(1 of them with other values"):
        (rec,) = list(NGSIMSource().read(txt_file(tmp_path, rows + [same, other])))
    assert rec.tracks.num_rows == 120
    assert rows_of(rec, 2)[0]["x"] == pytest.approx((200 - 20) * FT)  # the first in the file kept
    assert json.loads(rec.extra_metadata["ngsim.report"])["duplicate_rows"] == 2


def test_one_frame_gap_interpolated_longer_gap_left(tmp_path):
    rows = [r for r in base_rows() if not (r["Vehicle_ID"] == 1 and r["Frame_ID"] == 15)]
    rows = [r for r in rows if not (r["Vehicle_ID"] == 2 and r["Frame_ID"] in (20, 21, 22))]
    with pytest.warns(NGSIMWarning, match=r"1 one-frame gap\(s\) interpolated; 1 gap\(s\) longer"):
        (rec,) = list(NGSIMSource().read(txt_file(tmp_path, rows)))
    v1 = {r["frame"]: r for r in rows_of(rec, 1)}
    assert len(v1) == 20 and v1[15]["x"] == pytest.approx((100 + 5 * 5 - 7.5) * FT)
    assert v1[15]["src_lane_id"] == 2 and v1[15]["preceding_id"] == 2
    assert sorted(r["frame"] for r in rows_of(rec, 2)) == [f for f in range(10, 30) if f not in (20, 21, 22)]
    assert rows_of(rec, 2)[9]["vx"] == pytest.approx(40 * FT)


def test_periods_and_locations_of_a_combined_export_split_recordings(tmp_path):
    later = base_rows(T0_MS + 15 * 60 * 1000)  # the next 15-minute file: the same Vehicle_IDs again
    i80 = [dict(r, Location="i-80") for r in base_rows(T0_MS + 86_400_000)]
    path = write_csv(tmp_path / "combined.csv", base_rows() + later + i80, location="us-101")
    src = NGSIMSource()
    with pytest.warns(NGSIMWarning, match=r"us-101 holds 2 periods and 6 Vehicle_ID\(s\) are reused"):
        assert src.count(path) == 3
        recs = list(src.read(path))
    assert [r.recording_id for r in recs] == ["i-80_20050616_0750", RID, "us-101_20050615_0805"]
    assert [r.tracks.num_rows for r in recs] == [120, 120, 120]
    assert recs[0].lanes.num_rows == 4  # on I-80 lane 6 is a mainline lane
    same = [r.tracks.drop_columns(["recording_id"]) for r in recs[1:]]
    assert same[0].equals(same[1])  # the same frames and vehicles, on its own clock
    assert recs[2].meta["time_origin_ns"] - recs[1].meta["time_origin_ns"] == 15 * 60 * 10**9
    assert [r.recording_id for r in src.read(path, recordings={2})] == [RID]


def test_unknown_class_reported(tmp_path):
    with pytest.warns(NGSIMWarning, match=r"1 vehicle\(s\) of unknown v_Class \[9\]"):
        list(NGSIMSource().read(txt_file(tmp_path)))


def test_smoothing_is_off_by_default_and_reduces_jitter(tmp_path):
    rows = base_rows()
    for r in rows:
        if r["Vehicle_ID"] == 1:
            r["Local_X"] = 18.0 + (0.5 if r["Frame_ID"] % 2 else -0.5)  # 1 ft of frame-to-frame jitter
    path = txt_file(tmp_path, rows)
    (raw,) = read(path)
    (smooth,) = read(path, ngsim_smooth=0.3)
    y_raw = np.array([r["y"] for r in rows_of(raw, 1)])
    y_smooth = np.array([r["y"] for r in rows_of(smooth, 1)])
    assert y_raw[:2] == pytest.approx([-17.5 * FT, -18.5 * FT])  # as in the file
    assert np.abs(np.diff(y_smooth)).max() < 0.2 * np.abs(np.diff(y_raw)).min()  # 1 ft steps gone
    assert np.mean(y_smooth) == pytest.approx(-18 * FT, abs=0.02)
    with pytest.raises(SourceError, match="--ngsim-smooth must be 0 to 5"):
        read(path, ngsim_smooth=-1)
    with pytest.raises(SourceError, match="unknown NGSIM location 'mars'"):
        read(path, ngsim_location="mars")


# ---- errors name file, line and column ----------------------------------------------------------------


def _lines(path):
    return path.read_text().splitlines()


def _write_lines(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def test_txt_non_numeric_cell(tmp_path):
    path = txt_file(tmp_path)
    lines = _lines(path)
    cells = lines[6].split()
    cells[5] = "abc"
    lines[6] = "  ".join(cells)
    _write_lines(path, lines)
    with pytest.raises(SourceError, match=rf"{path}:7, column 'Local_Y': 'abc' is not a number"):
        parse_file(path)


def test_txt_wrong_number_of_fields(tmp_path):
    path = txt_file(tmp_path)
    lines = _lines(path)
    lines[40] = " ".join(lines[40].split()[:17])
    _write_lines(path, lines)
    with pytest.raises(SourceError, match=rf"{path}:41: line has 17 fields, expected 18"):
        parse_file(path)


def test_txt_frame_not_an_integer_in_a_later_block(tmp_path):
    path = txt_file(tmp_path)
    lines = _lines(path)
    cells = lines[99].split()
    cells[1] = "10.5"
    lines[99] = " ".join(cells)
    _write_lines(path, lines)
    with pytest.raises(SourceError, match=rf"{path}:100, column 'Frame_ID': value 10.5 is not an integer"):
        parse_file(path, block_bytes=2048)


def test_csv_missing_header_column(tmp_path):
    path = write_csv(tmp_path / "a.csv", base_rows())
    lines = _lines(path)
    lines[0] = lines[0].replace("v_Vel", "speed")
    _write_lines(path, lines)
    with pytest.raises(SourceError, match=rf"{path}:1: missing column\(s\) v_Vel"):
        parse_file(path)


@pytest.mark.parametrize(
    ("line", "cell", "value", "message"),
    [
        (5, 4, "x", r"column 'Local_X': 'x' is not a number"),
        (90, 1, "", r"column 'Frame_ID': empty cell"),
        (90, 0, "7.5", r"column 'Vehicle_ID': '7.5' is not an integer"),
        (12, 8, "-15.0", r"column 'v_Length': value -15 must be positive"),
        (33, 13, "-1", r"column 'Lane_ID': value -1 is outside 0..32767"),
    ],
)
def test_csv_bad_cells_named_by_line_and_column(tmp_path, line, cell, value, message):
    path = write_csv(tmp_path / "a.csv", base_rows(), location="us-101")
    lines = _lines(path)
    cells = lines[line - 1].split(",")
    cells[cell] = value
    lines[line - 1] = ",".join(cells)
    _write_lines(path, lines)
    with pytest.raises(SourceError, match=rf"{path}:{line}, {message}"):
        parse_file(path, block_bytes=1024)  # several blocks: the line is counted across them


def test_csv_ragged_line(tmp_path):
    path = write_csv(tmp_path / "a.csv", base_rows())
    lines = _lines(path)
    lines[70] += ",1"
    _write_lines(path, lines)
    with pytest.raises(SourceError, match=rf"{path}:71: line has 19 fields, the header has 18"):
        parse_file(path, block_bytes=1024)


def test_lanes_counted_from_the_wrong_side_refused(tmp_path):
    rows = [dict(r, Local_X=48.0 - r["Local_X"]) for r in base_rows()]
    with pytest.raises(
        SourceError, match=r"column 'Lane_ID': lane 1 \(median Local_X 42.0 ft\) is not left of"
    ):
        read(txt_file(tmp_path, rows))


def test_not_ngsim_files(tmp_path):
    (tmp_path / "notes.txt").write_text("hello world\n")
    src = NGSIMSource()
    assert not src.looks_like(tmp_path / "notes.txt") and not src.looks_like(tmp_path)
    assert src.looks_like(txt_file(tmp_path)) and src.looks_like(tmp_path)  # a folder holding one
    one = [row(1, 10, 6.0, 10.0, lane=1)]
    assert len(read(write_txt(tmp_path / "one" / "x.txt", one), ngsim_location="i-80")) == 1


def test_source_declares_the_layouts_locations():
    from samllm.converters import ngsim_layout, ngsim_source

    assert ngsim_source.LOCATIONS == tuple(ngsim_layout.LOCATIONS)
    assert {o.key for o in NGSIMSource.options} == {"ngsim_location", "ngsim_aux_lanes", "ngsim_smooth"}


def test_gzip_and_headerless_csv_read_the_same(tmp_path):
    import gzip

    (a,) = read(txt_file(tmp_path))
    plain = write_csv(tmp_path / "us-101" / "x.csv", base_rows())
    gz = tmp_path / "us-101" / "y.csv.gz"
    gz.write_bytes(gzip.compress(plain.read_bytes()))
    headerless = tmp_path / "us-101" / "z.csv"
    headerless.write_text("\n".join(plain.read_text().splitlines()[1:]) + "\n")
    txt_gz = tmp_path / "us-101" / "w.txt.gz"
    txt_gz.write_bytes(gzip.compress(txt_file(tmp_path).read_bytes()))
    for path in (gz, headerless, txt_gz):
        (b,) = read(path)
        assert a.tracks.equals(b.tracks) and a.agents.equals(b.agents), path
    assert parse_file(headerless).kind == "csv-no-header" and parse_file(txt_gz).kind == "txt"


def test_csv_header_names_matched_ignoring_case(tmp_path):
    (a,) = read(txt_file(tmp_path))
    path = write_csv(tmp_path / "export.csv", base_rows(), location="us-101")
    lines = _lines(path)
    _write_lines(path, [lines[0].replace("v_Length", "v_length").replace("Location", "location"), *lines[1:]])
    (b,) = read(path)
    assert a.tracks.equals(b.tracks)
    _write_lines(path, [lines[0].replace("Total_Frames", "v_length"), *lines[1:]])
    with pytest.raises(SourceError, match=r":1: column\(s\) v_Length appear twice"):
        parse_file(path)


def test_marking_at_the_median_switch_position_with_enough_switches(tmp_path):
    # 12 vehicles drift from lane 2 (18 ft) to lane 1 (6 ft), 0.4 ft a frame, NGSIM switching their Lane_ID
    # below 13 ft (between 13.2 and 12.8): the marking is put at 13 ft, not midway between the medians (12)
    rows = []
    for v in range(1, 13):
        for k in range(60):
            x = round(max(18.0 - 0.4 * k, 6.0), 3)
            rows.append(row(v, 10 + k, x, 30.0 * v + 5 * k, lane=1 if x < 13 else 2))
    rows += [row(20 + j, 10 + k, 6.0 + 12 * j, 1000.0 + 5 * k, lane=1 + j) for j in (0, 1) for k in range(60)]
    (rec,) = read(txt_file(tmp_path, rows))
    lanes = {r["lane_id"]: r for r in rec.lanes.to_pylist()}
    assert lanes[2]["right_marking_y"][0] == pytest.approx(-13 * FT)  # lane 2 is NGSIM's lane 1 (left)
    report = json.loads(rec.extra_metadata["ngsim.report"])
    assert report["lane_changes"] == 12 and report["lane_changes_off_marking"] == 0
    events = detect_lane_changes(TrackIndex(rec))
    assert len(events) == 12 and set(events.intention) == {LEFT}
    assert events.t_ins == pytest.approx([1.25] * 12)  # 13.2 -> 12.8 ft at frames 22 -> 23: halfway


def test_csv_carriage_return_inside_a_line_is_named(tmp_path):
    """Found by tests/fuzz: a CR in the middle of a CSV line was a csv.Error, not a SourceError."""
    path = write_csv(tmp_path / "export.csv", traffic_rows(frames=40, per_lane=2))
    lines = path.read_bytes().split(b"\n")
    lines[5] = lines[5].replace(b",", b",\r", 1)
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(SourceError, match="line is not CSV") as exc:
        list(NGSIMSource().read(path))
    assert exc.value.line == 6
