"""Lane-change statistics on hand-made recordings with known lane changes (exact durations, displacements)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pytest
from click.testing import CliRunner

from samllm import schema
from samllm.lanes import assign_lane_ids, lanes_table, straight_lanes
from samllm.recording import Recording
from samllm.stats import format_stats, lane_change_events, lane_change_stats

FPS = 25.0
W = 3.75  # lane width (m)
D = 5.0  # lane-change duration of the sinusoidal (classical SAM) profile (s)
THR = 0.05
# Map frame (y up): carriageway 1 drives towards -x on the upper lanes, carriageway 2 towards +x below.
UPPER = [-8.5, -12.25, -16.0, -19.75]
LOWER = [-23.5, -27.25, -31.0, -34.75]


def _sam(t: np.ndarray, t0: float, y0: float, w: float) -> tuple[np.ndarray, np.ndarray]:
    """Lateral position and speed of a sinusoidal lane change of width w starting at t0 (duration D)."""
    tau = np.clip(t - t0, 0.0, D)
    y = y0 + w * (tau / D - np.sin(2 * np.pi * tau / D) / (2 * np.pi))
    vy = np.where((t > t0) & (t < t0 + D), w / D * (1 - np.cos(2 * np.pi * tau / D)), 0.0)
    return y, vy


def _recording(vehicles: list[dict]) -> Recording:
    """vehicles: dicts with id, cw (1|2), frames (first, last), t0 (lane change start, s, or None), y0, w."""
    lanes = lanes_table(
        straight_lanes("T", 1, -1, UPPER, (0, 420)) + straight_lanes("T", 2, 1, LOWER, (0, 420))
    )
    rows = []
    for v in vehicles:
        frames = np.arange(v["frames"][0], v["frames"][1] + 1)
        t = (frames - 1) / FPS
        vx = -30.0 if v["cw"] == 1 else 30.0
        x = (400.0 if v["cw"] == 1 else 20.0) + vx * (t - t[0])
        if v.get("t0") is None:
            y, vy = np.full(len(t), v["y0"]), np.zeros(len(t))
        else:
            y, vy = _sam(t, v["t0"], v["y0"], v["w"])
        rows.append(
            {
                "frame": frames,
                "t": t,
                "agent_id": np.full(len(t), v["id"]),
                "x": x,
                "y": y,
                "vx": np.full(len(t), vx),
                "vy": vy,
                "cw": np.full(len(t), v["cw"]),
            }
        )
    cols = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    lane = assign_lane_ids(cols["x"], cols["y"], cols["cw"], lanes)
    order = np.lexsort((cols["agent_id"], cols["frame"]))
    n = len(order)
    tracks = pa.table(
        {
            "recording_id": pa.array(["T"] * n),
            "frame": pa.array(cols["frame"][order], pa.int32()),
            "t": cols["t"][order],
            "agent_id": cols["agent_id"][order],
            "x": cols["x"][order],
            "y": cols["y"][order],
            "vx": cols["vx"][order],
            "vy": cols["vy"][order],
            "ax": np.zeros(n),
            "ay": np.zeros(n),
            "heading": np.where(cols["vx"][order] > 0, 0.0, np.pi),
            "length": np.full(n, 4.5),
            "width": np.full(n, 1.8),
            "lane_id": pa.array(lane[order], pa.int16(), mask=lane[order] == 0),
        }
    )
    ids = [v["id"] for v in vehicles]
    agents = pa.table(
        {
            "recording_id": ["T"] * len(ids),
            "agent_id": pa.array(ids, pa.int64()),
            "class": ["car"] * len(ids),
            "length": [4.5] * len(ids),
            "width": [1.8] * len(ids),
            "driving_direction": pa.array([v["cw"] for v in vehicles], pa.int8()),
            "first_frame": pa.array([v["frames"][0] for v in vehicles], pa.int32()),
            "last_frame": pa.array([v["frames"][1] for v in vehicles], pa.int32()),
            "num_lane_changes": pa.array([0 if v.get("t0") is None else 1 for v in vehicles], pa.int16()),
        }
    )
    last = max(v["frames"][1] for v in vehicles)
    meta = {
        "recording_id": "T",
        "source": "highD",
        "source_path": None,
        "speed_limit": None,
        "location_id": None,
        "month": None,
        "weekday": None,
        "start_time": None,
        "frame_rate": FPS,
        "first_frame": 1,
        "num_frames": last,
        "duration": (last - 1) / FPS,
        "num_agents": len(ids),
        "lanes_inferred": False,
        "schema_version": schema.version(),
    }
    return Recording(meta, tracks, agents, lanes).validated("test")


# Carriageway 2 (towards +x): left is +y. Lane 1 (rightmost) centre -32.875, lane 2 -29.125.
LEFT_CW2 = {"id": 1, "cw": 2, "frames": (1, 301), "t0": 3.5, "y0": -32.875, "w": W}
# Carriageway 1 (towards -x): left is -y, so a right change (lane 2 -> lane 1) moves towards +y.
RIGHT_CW1 = {"id": 2, "cw": 1, "frames": (1, 301), "t0": 3.5, "y0": -14.125, "w": W}
# Starts mid-change: counted, but not complete.
CUT_OFF = {"id": 3, "cw": 2, "frames": (126, 301), "t0": 3.5, "y0": -32.875, "w": W}
# Movement complete, but the track ends 3 s after the crossing (< 4 s horizon).
SHORT_HORIZON = {"id": 4, "cw": 2, "frames": (1, 226), "t0": 3.5, "y0": -32.875, "w": W}
KEEP = {"id": 5, "cw": 2, "frames": (1, 301), "t0": None, "y0": -29.125, "w": 0}


def _expected_duration() -> float:
    # vy > THR  <=>  cos(2 pi tau / D) < 1 - THR D / W; the run lasts D - 2 tau0, sampled at FPS.
    tau0 = D / (2 * np.pi) * np.arccos(1 - THR * D / W)
    return D - 2 * tau0


def _expected_5_95() -> float:
    tau = np.linspace(0, D, 200001)
    p = tau / D - np.sin(2 * np.pi * tau / D) / (2 * np.pi)
    return float(tau[np.argmax(p >= 0.95)] - tau[np.argmax(p >= 0.05)])


def test_known_lane_changes_both_directions():
    ev = lane_change_events(_recording([LEFT_CW2, RIGHT_CW1]), threshold=THR)
    assert ev["agent_id"].tolist() == [1, 2]
    assert ev["direction"].tolist() == [1, -1]  # left on carriageway 2, right on carriageway 1
    assert ev["from_lane"].tolist() == [1, 2] and ev["to_lane"].tolist() == [2, 1]
    assert ev["complete"].all() and ev["sample_complete"].all()
    # The boundary is crossed half-way, at t0 + D / 2 = 6.0 s (interpolated between frames).
    assert ev["t_cross"] == pytest.approx([6.0, 6.0], abs=1e-3)
    assert ev["duration"] == pytest.approx([_expected_duration()] * 2, abs=1.01 / FPS)
    assert ev["duration_5_95"] == pytest.approx([_expected_5_95()] * 2, abs=1.01 / FPS)
    assert ev["displacement"] == pytest.approx([W, W], abs=0.01)
    assert ev["peak_lat_speed"] == pytest.approx([2 * W / D] * 2, abs=1e-3)  # 1.5 m/s at mid-change


def test_cut_off_and_short_horizon():
    ev = lane_change_events(_recording([CUT_OFF, SHORT_HORIZON]), threshold=THR)
    assert ev["complete"].tolist() == [False, True]
    assert np.isnan(ev["duration"][0]) and ev["duration"][1] == pytest.approx(
        _expected_duration(), abs=1.01 / FPS
    )
    # CUT_OFF starts at t = 5 s: 1 s of history only; SHORT_HORIZON ends at 9 s: 3 s of horizon.
    assert ev["sample_complete"].tolist() == [False, False]
    ev = lane_change_events(_recording([SHORT_HORIZON]), threshold=THR, horizon=3.0)
    assert ev["sample_complete"].tolist() == [True]


def test_pooled_stats_and_per_vehicle_figures():
    recs = [_recording([LEFT_CW2, RIGHT_CW1, KEEP]), _recording([CUT_OFF, KEEP])]
    s = lane_change_stats(recs, threshold=THR)
    assert s["recordings"] == 2 and s["vehicles"] == 5
    assert s["lane_changes"] == {
        "total": 3,
        "left": 2,
        "right": 1,
        "by_carriageway": {"1": 1, "2": 2},
        "per_vehicle": 0.6,
        "vehicles_changing_share": 0.6,
    }
    assert s["complete"]["count"] == 2 and s["complete"]["left"] == 1 and s["complete"]["right"] == 1
    assert s["complete"]["displacement_m"]["median"] == pytest.approx(W, abs=0.01)
    assert s["sample_complete"]["count"] == 2
    # Visibility: 301 frames = 12.04 s for four tracks, 176 frames = 7.04 s for one.
    assert s["visibility_s"]["median"] == pytest.approx(12.04)
    assert s["visibility_s"]["p5"] == pytest.approx(7.04 + 0.2 * 5.0)
    text = format_stats(s)
    assert "lane changes      3 (left 2, right 1" in text and "sample-complete 2" in text


def test_threshold_changes_duration():
    rec = _recording([LEFT_CW2])
    low = lane_change_events(rec, threshold=0.05)["duration"][0]
    high = lane_change_events(rec, threshold=0.5)["duration"][0]
    assert high < low - 1.0


def test_no_lane_changes():
    s = lane_change_stats([_recording([KEEP])])
    assert s["lane_changes"]["total"] == 0 and s["complete"]["duration_s"]["median"] is None
    assert "n/a" in format_stats(s)


def test_cli_stats_on_synthetic_highd(tmp_path):
    from samllm.cli.main import cli
    from samllm.synthetic import write_synthetic_highd

    write_synthetic_highd(tmp_path, num_vehicles=30, num_frames=1500, lane_change_share=0.5, seed=3)
    res = CliRunner().invoke(cli, ["stats", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.output)
    assert s["vehicles"] == 30 and s["lane_changes"]["total"] > 0
    # The synthetic changes are 5 s sinusoids across 3.75 m lanes: same figures as computed above.
    assert s["complete"]["peak_lat_speed_mps"]["median"] == pytest.approx(1.5, abs=0.01)
    assert s["complete"]["displacement_m"]["median"] == pytest.approx(3.75, abs=0.02)
    res = CliRunner().invoke(cli, ["stats", str(tmp_path / "nothing")])
    assert res.exit_code != 0


def test_same_figures_raw_and_converted(tmp_path):
    """Raw highD-format files and their converted Parquet folders give identical statistics."""
    from pathlib import Path

    from samllm.cli.main import cli
    from samllm.converters.highd import find_recordings, read_recording
    from samllm.store import save_parquet

    sample = Path(__file__).resolve().parent.parent / "sample"
    raw = read_recording(find_recordings(sample, {1})[0])
    save_parquet(raw, tmp_path / "conv" / "01")
    runner = CliRunner()
    a = json.loads(runner.invoke(cli, ["stats", str(sample), "--recordings", "1", "--json"]).output)
    b = json.loads(
        runner.invoke(cli, ["stats", str(tmp_path / "conv"), "--json"]).output
    )  # folder of folders
    assert a == b and a["lane_changes"]["total"] == 52


def test_statistics_and_samples_use_one_lane_change_definition(synthetic_recording):
    """The README promises one set of definitions: stats' events are exactly the events samples are cut at."""
    from samllm.samples.events import detect_lane_changes
    from samllm.samples.tracks import TrackIndex

    ev = lane_change_events(synthetic_recording)
    ch = detect_lane_changes(TrackIndex(synthetic_recording))
    assert len(ev["agent_id"]) == len(ch) > 10
    np.testing.assert_array_equal(ev["agent_id"], ch.agent_id)
    np.testing.assert_array_equal(ev["t_cross"], ch.t_ins)  # the same crossing time, bit for bit
    np.testing.assert_array_equal(ev["direction"], np.where(ch.intention == 1, 1, -1))
    np.testing.assert_array_equal(ev["frame"], ch.frame_before + 1)


def test_a_two_lane_jump_between_frames_is_no_lane_change_for_either(synthetic_recording):
    import pyarrow.compute as pc

    from samllm.samples.events import detect_lane_changes
    from samllm.samples.tracks import TrackIndex

    rec = synthetic_recording
    first = detect_lane_changes(TrackIndex(rec))
    agent, frame = int(first.agent_id[0]), int(first.frame_before[0])
    tr = rec.tracks
    # That vehicle's lane id jumps by two at its first change (a lane-assignment glitch).
    after = pc.and_(pc.equal(tr["agent_id"], agent), pc.greater(tr["frame"], frame)).to_numpy(
        zero_copy_only=False
    )
    lane = tr["lane_id"].to_numpy(zero_copy_only=False).astype(float)
    step = float(first.to_lane[0]) - float(first.from_lane[0])
    lane[after] += step
    new = tr.set_column(tr.schema.get_field_index("lane_id"), "lane_id", pa.array(lane, pa.int16()))
    jumped = Recording(rec.meta, new, rec.agents, rec.lanes)
    ev = lane_change_events(jumped)
    ch = detect_lane_changes(TrackIndex(jumped))
    assert ch.dropped["multi_lane_jump"] >= 1
    assert len(ev["agent_id"]) == len(ch) == len(first) - 1
