"""Samples: lane-change events, keep-lane sampling, target frames, neighbour slots, ground truth, no
future."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest

from samllm import schema
from samllm.converters import highd
from samllm.lanes import assign_lane_ids, lanes_table, straight_lanes
from samllm.recording import Recording
from samllm.samples.build import build_recording_samples, keep_lane_candidates
from samllm.samples.config import SampleConfig
from samllm.samples.events import detect_lane_changes
from samllm.samples.make import make_samples
from samllm.samples.tracks import TrackIndex
from samllm.synthetic import write_synthetic_highd

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    prefix = write_synthetic_highd(out, num_vehicles=80, num_frames=4000, lane_change_share=0.5, seed=4)
    files = highd.find_recordings(prefix)[0]
    rec = highd.read_recording(files)
    meta = pa.csv.read_csv(files.tracks_meta).to_pylist()
    return rec, meta


def _expected_crossings(meta):
    """Synthetic lane changes: classical SAM of 5 s centred on the track, so the crossing is at its middle."""
    out = {}
    for m in meta:
        if m["numLaneChanges"]:
            out[m["id"]] = ((m["initialFrame"] - 1) + m["numFrames"] / 2) / 25.0
    return out


def test_lane_change_events_at_the_interpolated_boundary_crossing(synth):
    rec, meta = synth
    ev = detect_lane_changes(TrackIndex(rec))
    expected = _expected_crossings(meta)
    assert len(ev) == len(expected) > 10
    got = dict(zip(ev.agent_id.tolist(), ev.t_ins.tolist(), strict=True))
    err = np.array([got[a] - expected[a] for a in expected])
    # Positions are rounded to 1 cm in the CSV; at 1.5 m/s lateral speed that is < 10 ms.
    assert np.max(np.abs(err)) < 0.01
    # Interpolation matters: frames are 40 ms apart and the crossing falls between them.
    assert (
        np.mean(
            np.abs(np.round(np.array(list(got.values())) * 25) / 25 - np.array(list(got.values()))) > 1e-3
        )
        > 0.3
    )


def test_intention_from_the_drivers_point_of_view_in_both_directions(synth):
    rec, meta = synth
    ev = detect_lane_changes(TrackIndex(rec))
    agents = rec.agents.to_pylist()
    direction = {a["agent_id"]: a["driving_direction"] for a in agents}
    seen = set()
    tab = make_samples(rec, ev.agent_id, ev.t_ins, True, intention=ev.intention, kind="lane_change")
    for row in tab.to_pylist():
        if row["drop_reason"]:
            continue
        d = direction[row["agent_id"]]
        seen.add((d, row["intention"]))
        # Left (1) ends at +y in the target frame, right (2) at -y, whatever the map direction.
        assert np.sign(row["gt_y"][-1]) == (1 if row["intention"] == 1 else -1)
        assert row["gt_x"][-1] > 80  # forward is +x for both carriageways
        # The remaining half of a 3.75 m lane change.
        assert abs(row["gt_y"][-1]) == pytest.approx(3.75 / 2, abs=0.02)
    assert seen == {(1, 1), (1, 2), (2, 1), (2, 2)}


def test_target_frame_transform_for_both_directions(synth):
    rec, _ = synth
    idx = TrackIndex(rec)
    ag = rec.agents.to_pylist()
    for direction, yaw in ((1, np.pi), (2, 0.0)):
        a = next(r for r in ag if r["driving_direction"] == direction and r["num_lane_changes"] == 0)
        t = (a["first_frame"] + 60 - 1) / 25.0
        row = make_samples(rec, [a["agent_id"]], [t], True, index=idx).to_pylist()[0]
        assert row["drop_reason"] is None
        assert row["yaw"] == pytest.approx(yaw)
        assert row["vx"] > 20 and abs(row["vy"]) < 1e-9
        assert (
            row["hist_x"][0] < -40
            and row["hist_x"][-1] == 0
            and row["hist_y"] == pytest.approx([0.0] * 6, abs=1e-9)
        )
        # History positions rebuilt into the map frame hit the track rows.
        tr = rec.tracks.filter(
            pc.and_(
                pc.equal(rec.tracks["agent_id"], a["agent_id"]),
                pc.equal(rec.tracks["frame"], a["first_frame"] + 10),
            )
        )
        mx = row["origin_x"] + np.cos(yaw) * row["hist_x"][0] - np.sin(yaw) * row["hist_y"][0]
        assert mx == pytest.approx(tr["x"][0].as_py(), abs=1e-9)


def test_straight_driving_gives_keep_samples(synth):
    rec, _ = synth
    table, stats = build_recording_samples(rec, SampleConfig(seed=1))
    keep = table.filter(pc.equal(table["intention"], 0)).to_pylist()
    lc = stats["samples"]["left"] + stats["samples"]["right"]
    assert len(keep) == round(lc * 1836 / (428 + 502))
    for row in keep:
        assert row["kind"] == "keep" and row["sam_W"] is None
        assert np.max(np.abs(row["gt_y"])) < 0.02 and np.max(np.abs(row["hist_y"])) < 0.02
        assert row["ans4_x"][0] == pytest.approx(row["gt_x"][24])  # 1 s = frame 25 of the ground truth
    assert len(table.column("gt_t")[0].as_py()) == 100
    again, _ = build_recording_samples(rec, SampleConfig(seed=1))
    assert again.column("sample_id").equals(table.column("sample_id"))
    other, _ = build_recording_samples(rec, SampleConfig(seed=2))
    assert set(other.column("sample_id").to_pylist()) != set(table.column("sample_id").to_pylist())


def test_keep_candidates_exclude_windows_with_a_lane_change(synth):
    rec, _ = synth
    idx = TrackIndex(rec)
    cfg = SampleConfig()
    ev = detect_lane_changes(idx)
    cand = keep_lane_candidates(idx, cfg, ev)
    t = idx.time_of(idx.frame[cand])
    m = cfg.keep_margin_s
    for a, te in zip(ev.agent_id, ev.t_ins, strict=True):
        near = (idx.agent[cand] == a) & (t >= te - cfg.horizon_s - m) & (t <= te + cfg.history_s + m)
        assert not near.any()
    # Without the margin, windows just before a crossing would be "keep" while the vehicle already drifts.
    loose = keep_lane_candidates(idx, SampleConfig(keep_margin_s=0.0), ev)
    assert len(loose) > len(cand)


def test_lane_change_samples_carry_the_sam_fit(synth):
    rec, _ = synth
    table, _ = build_recording_samples(rec, SampleConfig(sam_model="consistent"))
    lc = table.filter(pc.greater(table["intention"], 0))
    w, d, v0 = (lc[c].to_numpy() for c in ("sam_W", "sam_D", "sam_v0"))
    # Second half of a classical SAM lane change of 3.75 m in 5 s: W = 1.875, D = 2.5, v0 = 2 W / D.
    np.testing.assert_allclose(np.abs(w), 1.875, atol=0.02)
    np.testing.assert_allclose(d, 2.5, atol=0.05)
    np.testing.assert_allclose(np.abs(v0), 1.5, atol=0.02)
    assert lc["sam_rmse"].to_numpy().max() < 0.01
    assert np.all(np.sign(w) == np.where(lc["intention"].to_numpy() == 1, 1, -1))


def test_drop_reasons(synth):
    rec, _ = synth
    a = rec.agents.to_pylist()[0]
    t_first, t_last = (a["first_frame"] - 1) / 25.0, (a["last_frame"] - 1) / 25.0
    tab = make_samples(
        rec,
        [a["agent_id"], a["agent_id"], 99999, a["agent_id"]],
        [t_first + 1.0, t_last - 1.0, 10.0, t_first + 2.5],
        True,
    )
    assert tab["drop_reason"].to_pylist()[:3] == [
        "history_outside_track",
        "horizon_outside_track",
        "unknown_agent",
    ]
    tab2 = make_samples(rec, [a["agent_id"]], [t_last - 1.0], False)
    assert tab2["drop_reason"].to_pylist() == [None]
    assert "gt_x" not in tab2.column_names and tab2["intention"].to_pylist() == [None]


def test_without_future_no_row_after_t_is_read(synth):
    rec, _ = synth
    ids = rec.agents["agent_id"].to_numpy()[:30]
    firsts = rec.agents["first_frame"].to_numpy()[:30]
    t = (firsts - 1) / 25.0 + 2.5 + 0.013  # between frames: snapped back to the frame before
    cut_frame = int(np.floor(t.max() * 25)) + 1
    before = make_samples(rec, ids, t, False)
    # Scramble every row after the latest query frame: results must not change.
    tr = rec.tracks
    future = tr["frame"].to_numpy() > cut_frame
    cols = {c: tr[c] for c in tr.column_names}
    for c in ("x", "y", "vx", "vy", "ax", "ay"):
        v = tr[c].to_numpy().copy()
        v[future] += 1000.0
        cols[c] = pa.array(v)
    lane = tr["lane_id"].fill_null(0).to_numpy().copy()
    lane[future] = 1
    cols["lane_id"] = pa.array(lane, pa.int16())
    scrambled = Recording(rec.meta, pa.table(cols), rec.agents, rec.lanes)
    after = make_samples(scrambled, ids, t, False)
    assert before.equals(after)
    frames = before["t_ins"].to_numpy() * 25
    assert np.allclose(frames, np.round(frames), atol=1e-6)
    # Built the same way as event samples: the same t with the future gives the same scene.
    with_f = make_samples(rec, ids, before["t_ins"].to_numpy(), True)
    for c in ("vx", "hist_y", "nb_ahead_id", "lane_position"):
        assert with_f[c].equals(before[c])


# ---- neighbour slots on a hand-built scene ----


def _scene(vehicles: list[tuple], frames: int = 61) -> Recording:
    """Vehicles (id, carriageway, lane index 1..3 from the right, x at the last frame (t = 2.4 s), speed along
    travel, length), constant speeds."""
    marks = [0.0, 3.5, 7.0, 10.5]
    lanes = lanes_table(
        straight_lanes("T", 2, +1, [-m for m in marks], (-500, 500))
        + straight_lanes("T", 1, -1, [m + 20 for m in marks], (-500, 500))
    )
    rows = []
    for f in range(1, frames + 1):
        for vid, cw, lane, x0, v, length in vehicles:
            sgn = 1 if cw == 2 else -1
            # Carriageway 2 drives towards +x below y = 0: lane 1 (rightmost) is the lowest y; 1 is mirrored.
            y = -10.5 + marks[lane - 1] + 1.75 if cw == 2 else 20 + marks[3 - lane] + 1.75
            rows.append(
                {
                    "recording_id": "T",
                    "frame": f,
                    "t": (f - 1) / 25,
                    "agent_id": vid,
                    "x": x0 + sgn * v * (f - frames) / 25,
                    "y": y,
                    "vx": sgn * v,
                    "vy": 0.0,
                    "ax": 0.0,
                    "ay": 0.0,
                    "heading": 0.0 if sgn > 0 else np.pi,
                    "length": length,
                    "width": 1.8,
                    "cw": cw,
                }
            )
    rows.sort(key=lambda r: (r["frame"], r["agent_id"]))
    cw = np.array([r.pop("cw") for r in rows])
    tr = pa.Table.from_pylist(rows)
    lane_id = assign_lane_ids(tr["x"].to_numpy(), tr["y"].to_numpy(), cw, lanes)
    tr = tr.append_column("lane_id", pa.array(lane_id, pa.int16(), mask=lane_id == 0))
    agents = pa.Table.from_pylist(
        [
            {
                "recording_id": "T",
                "agent_id": vid,
                "class": "truck" if length > 10 else "car",
                "length": length,
                "width": 1.8,
                "driving_direction": cw,
                "first_frame": 1,
                "last_frame": frames,
                "num_lane_changes": 0,
            }
            for vid, cw, lane, x0, v, length in sorted(vehicles)
        ]
    )
    meta = {
        "recording_id": "T",
        "source": "test",
        "source_path": None,
        "frame_rate": 25.0,
        "first_frame": 1,
        "num_frames": frames,
        "duration": (frames - 1) / 25,
        "speed_limit": None,
        "location_id": None,
        "month": None,
        "weekday": None,
        "start_time": None,
        "num_agents": len(vehicles),
        "lanes_inferred": False,
        "schema_version": schema.version(),
    }
    return Recording(meta, tr, agents, lanes).validated()


def test_neighbour_slots_on_a_hand_built_scene():
    # Target 1 in the middle lane at x = 0 driving towards +x at 30 m/s.
    scene = _scene(
        [
            (1, 2, 2, 0.0, 30.0, 4.0),
            (2, 2, 2, 40.0, 25.0, 4.0),  # ahead (nearest)
            (3, 2, 2, 90.0, 35.0, 4.0),  # further ahead: not the slot
            (4, 2, 2, -30.0, 32.0, 15.0),  # behind, a truck
            (5, 2, 3, 3.0, 28.0, 4.0),  # left, overlapping boxes -> "left"
            (6, 2, 3, 20.0, 33.0, 4.0),  # left front
            (7, 2, 3, -150.0, 40.0, 4.0),  # left rear
            (8, 2, 1, 250.0, 20.0, 4.0),  # right front but beyond 200 m -> empty
            (9, 2, 1, -10.0, 31.0, 4.0),  # right rear (gap 6 m)
            (10, 1, 2, 0.0, 30.0, 4.0),  # other carriageway: never a neighbour
        ]
    )
    row = make_samples(scene, [1], [2.4], False).to_pylist()[0]
    assert row["drop_reason"] is None and row["lane_position"] == "middle" and row["num_lanes"] == 3
    expect = {
        "ahead": 2,
        "behind": 4,
        "left": 5,
        "left_front": 6,
        "left_rear": 7,
        "right_front": None,
        "right": None,
        "right_rear": 9,
    }
    assert {s: row[f"nb_{s}_id"] for s in expect} == expect
    assert row["nb_ahead_dx"] == pytest.approx(40.0) and row["nb_ahead_gap"] == pytest.approx(36.0)
    assert row["nb_ahead_vx"] == pytest.approx(25.0) and row["nb_behind_class"] == "truck"
    assert row["nb_behind_gap"] == pytest.approx(30.0 - 9.5)
    assert row["nb_left_dy"] == pytest.approx(3.5) and row["nb_left_gap"] == 0.0
    assert row["nb_right_rear_dy"] == pytest.approx(-3.5) and row["nb_right_rear_gap"] == pytest.approx(6.0)


def test_neighbour_slots_mirror_for_the_other_direction():
    # Carriageway 1 drives towards -x: "ahead" is at lower x, "left" is the lane with the higher lane id.
    scene = _scene(
        [
            (1, 1, 1, 0.0, 30.0, 4.0),
            (2, 1, 1, -50.0, 20.0, 4.0),
            (3, 1, 2, 30.0, 30.0, 4.0),
            (4, 1, 2, -20.0, 30.0, 4.0),
        ]
    )
    row = make_samples(scene, [1], [2.4], False).to_pylist()[0]
    assert row["lane_position"] == "rightmost" and row["yaw"] == pytest.approx(np.pi)
    assert (
        row["nb_ahead_id"] == 2
        and row["nb_ahead_dx"] == pytest.approx(50.0)
        and row["nb_ahead_vx"] == pytest.approx(20.0)
    )
    assert (
        row["nb_left_rear_id"] == 3
        and row["nb_left_front_id"] == 4
        and row["nb_left_rear_dy"] == pytest.approx(3.5)
    )
    assert row["nb_right_front_id"] is None


def _sample_recordings() -> list:
    folder = REPO / "sample"
    if not folder.is_dir():
        return []
    try:
        return highd.find_recordings(folder)
    except Exception:
        return []


_PAIRS = {
    "ahead": "preceding_id",
    "behind": "following_id",
    "left_front": "left_preceding_id",
    "left": "left_alongside_id",
    "left_rear": "left_following_id",
    "right_front": "right_preceding_id",
    "right": "right_alongside_id",
    "right_rear": "right_following_id",
}


def _agreement(rec: Recording, source: dict[str, np.ndarray], n: int = 3000) -> dict[str, float]:
    """Share of rows (with a neighbour on either side) where our slot id equals the source's column."""
    rng = np.random.default_rng(0)
    tr = rec.tracks
    pick = rng.choice(tr.num_rows, size=min(n, tr.num_rows), replace=False)
    sub = tr.take(pa.array(pick))
    # highD has no 200 m limit: compare with an unlimited range.
    out = make_samples(
        rec, sub["agent_id"].to_numpy(), sub["t"].to_numpy(), False, SampleConfig(neighbour_range_m=1e6)
    )
    ok = pc.is_null(out["drop_reason"]).to_numpy(zero_copy_only=False)
    res = {}
    for slot, col in _PAIRS.items():
        src = np.nan_to_num(np.asarray(source[col], dtype=float)[pick]).astype(np.int64)[ok]
        ours = out[f"nb_{slot}_id"].fill_null(0).to_numpy()[ok]
        both = (src > 0) | (ours > 0)
        res[slot] = (float(np.mean(src[both] == ours[both])), int(both.sum()))
    return res


def test_neighbour_slots_agree_with_highd_style_columns_computed_independently(synth):
    from samllm.simulate.neighbours import neighbours

    rec, _ = synth
    tr = rec.tracks
    direction = rec.agents["driving_direction"].to_numpy()[
        np.searchsorted(rec.agents["agent_id"].to_numpy(), tr["agent_id"].to_numpy())
    ]
    cols = neighbours(
        tr["frame"].to_numpy(),
        tr["agent_id"].to_numpy(),
        tr["src_lane_id"].to_numpy(),
        direction,
        tr["x"].to_numpy(),
        tr["length"].to_numpy(),
        tr["vx"].to_numpy(),
    )
    names = {
        "precedingId": "preceding_id",
        "followingId": "following_id",
        "leftPrecedingId": "left_preceding_id",
        "leftAlongsideId": "left_alongside_id",
        "leftFollowingId": "left_following_id",
        "rightPrecedingId": "right_preceding_id",
        "rightAlongsideId": "right_alongside_id",
        "rightFollowingId": "right_following_id",
    }
    agree = _agreement(rec, {names[k]: v for k, v in cols.items() if k in names})
    for slot, (share, n) in agree.items():
        assert n > 0 and share > 0.99, f"{slot}: {share:.3f} of {n}"


@pytest.mark.skipif(
    not _sample_recordings(),
    reason="the embedded sample/ recording (highD format with neighbour columns) is not there yet",
)
def test_neighbour_slots_agree_with_highd_columns_on_the_sample():
    rec = highd.read_recording(_sample_recordings()[0])
    if "preceding_id" not in rec.tracks.column_names:
        pytest.skip("the sample has no neighbour columns")
    source = {c: rec.tracks[c].fill_null(0).to_numpy() for c in _PAIRS.values()}
    for slot, (share, n) in _agreement(rec, source).items():
        assert share > 0.95, f"{slot}: {share:.3f} agreement with {_PAIRS[slot]} over {n} rows"


def test_make_samples_output_conforms_to_the_schema(synth):
    """Every column make_samples writes is declared in schemas/unified.json (nothing invents columns)."""
    from samllm import schema

    rec, _ = synth
    a = rec.agents.to_pylist()[0]
    t0 = (a["first_frame"] - rec.meta["first_frame"]) / rec.frame_rate + 2.0
    for with_future in (True, False):
        tab = make_samples(rec, [a["agent_id"], 99999], [t0, t0], with_future)
        assert set(tab.column_names) <= set(schema.field_names("samples"))
        assert tab["drop_reason"].to_pylist() == [None, "unknown_agent"]
        assert schema.conform("samples", tab.slice(0, 1)).num_rows == 1  # a usable row is a valid sample
