"""Simulated highD recordings: geometry and neighbour definitions, SUMO-state conversion (no SUMO needed),
the embedded sample's conformance, and, with SUMO installed, byte-for-byte determinism by seed."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from samllm.converters.highd import find_recordings, read_recording
from samllm.errors import SamllmError
from samllm.lanes import assign_lane_ids, lanes_table, straight_lanes
from samllm.simulate.config import SimConfig
from samllm.simulate.demand import VehicleType
from samllm.simulate.highd_files import write_highd
from samllm.simulate.neighbours import neighbours
from samllm.simulate.network import geometry
from samllm.simulate.sumo_run import RawStates
from samllm.simulate.to_highd import build
from samllm.stats import lane_change_stats
from samllm.validate import check_highd

SAMPLE = Path(__file__).resolve().parent.parent / "sample"


def test_geometry_markings_and_lane_ids():
    g3 = geometry(SimConfig())
    assert g3.upper_markings == (8.5, 12.25, 16.0, 19.75) and g3.lower_markings == (22.75, 26.5, 30.25, 34.0)
    assert g3.x0 == 1290.0  # the 420 m window in the middle of the 3 km road
    d = np.array([1, 1, 1, 1, 2, 2, 2, 2])
    y = np.array([10.0, 12.25, 12.26, 19.0, 24.0, 26.5, 30.0, 33.9])
    assert g3.lane_id(d, y).tolist() == [2, 2, 3, 4, 6, 6, 7, 8]  # on a marking: the lane above
    g2 = geometry(SimConfig(lanes=2, lane_width=3.5, median=2.0))
    assert g2.upper_markings == (8.5, 12.0, 15.5) and g2.lower_markings == (17.5, 21.0, 24.5)
    assert g2.lane_id(np.array([1, 1, 2, 2]), np.array([9.0, 15.0, 18.0, 24.0])).tolist() == [2, 3, 5, 6]


@pytest.mark.parametrize("lanes", [2, 3])
def test_lane_ids_agree_with_the_converter(lanes):
    g = geometry(SimConfig(lanes=lanes))
    rng = np.random.default_rng(1)
    up, lo = np.array(g.upper_markings), np.array(g.lower_markings)
    y = np.r_[rng.uniform(up[0] + 0.01, up[-1], 500), up[1:-1], rng.uniform(lo[0] + 0.01, lo[-1], 500), lo[1:-1]]
    d = np.r_[np.ones(500 + lanes - 1, int), np.full(500 + lanes - 1, 2)]
    src = g.lane_id(d, y)
    lanes_t = lanes_table(straight_lanes("S", 1, -1, [-v for v in up], (0, 420))
                          + straight_lanes("S", 2, 1, [-v for v in lo], (0, 420)))  # fmt: skip
    unified = assign_lane_ids(np.full(len(y), 100.0), 0.0 - y, d, lanes_t)
    expected = np.where(d == 1, src - 1, 2 * lanes + 3 - src)  # highD laneId -> lane 1 = rightmost
    assert (unified == expected).all()


def test_neighbours_in_one_frame():
    # Direction 2 (towards +x), lanes 6 (left) 7 8 (right); direction 1 (towards -x): lane 4 is left of 3.
    vid = np.array([1, 2, 3, 4, 5, 6, 7, 8, 9])
    lane = np.array([7, 7, 7, 6, 6, 8, 3, 3, 4])
    direction = np.array([2, 2, 2, 2, 2, 2, 1, 1, 1])
    x = np.array([100.0, 120.0, 80.0, 102.0, 130.0, 60.0, 200.0, 180.0, 201.0])
    vx = np.array([30.0, 25.0, 30.0, 30.0, 30.0, 30.0, -30.0, -28.0, -30.0])
    nb = neighbours(np.ones(9, int), vid, lane, direction, x, np.full(9, 4.0), vx)
    assert nb["precedingId"].tolist() == [2, 0, 1, 5, 0, 0, 8, 0, 0]
    assert nb["followingId"].tolist() == [3, 1, 0, 0, 4, 0, 0, 7, 0]
    assert nb["leftAlongsideId"].tolist() == [4, 0, 0, 0, 0, 0, 9, 0, 0]
    assert nb["leftPrecedingId"].tolist() == [5, 5, 4, 0, 0, 3, 0, 0, 0]
    assert nb["leftFollowingId"].tolist() == [0, 4, 0, 0, 0, 0, 0, 9, 0]
    assert nb["rightPrecedingId"].tolist() == [0, 0, 0, 2, 0, 0, 0, 0, 8]
    assert nb["rightAlongsideId"].tolist() == [0, 0, 0, 1, 0, 0, 0, 0, 7]
    assert nb["rightFollowingId"].tolist() == [6, 6, 6, 3, 2, 0, 0, 0, 0]
    assert nb["dhw"][0] == pytest.approx((120 - 2) - (100 + 2))
    assert nb["thw"][0] == pytest.approx(16 / 30)
    assert nb["ttc"][0] == pytest.approx(16 / 5)
    assert nb["ttc"][2] == 0.0  # same speed as the preceding vehicle: no collision course
    assert nb["dhw"][6] == pytest.approx(16.0) and nb["precedingXVelocity"][6] == -28.0
    assert nb["dhw"][1] == 0.0 and nb["precedingXVelocity"][1] == 0.0


def _vtype(name: str, length: float, width: float, truck: bool = False) -> VehicleType:
    return VehicleType(name, truck, length, width, 30.0, 2.0, 4.0, 1.0, 2.5, 1.0, 1.0, 0.6)


def _raw(cfg: SimConfig) -> tuple[RawStates, dict[str, VehicleType]]:
    """Three vehicles of known motion: E0 and E1 eastbound on SUMO lane E_1 (E1 drives side by side with
    E0 from frame 200 on), W0 westbound on W_0 (the rightmost, top lane)."""
    n = cfg.num_frames
    f = np.arange(1, n + 1)
    t = (f - 1) / cfg.frame_rate
    x0 = cfg.window_start
    rows = []
    for k, (front0, v, y, angle) in enumerate(
        [(x0 - 30.0, 30.0, -7.125, 90.0), (x0 - 38.0, 30.0, -7.125, 90.0),
         (x0 + cfg.window + 10.0, -25.0, 10.875, 270.0)]  # fmt: skip
    ):
        xs = front0 + v * t
        if k == 1:  # 8 m behind E0 until frame 200, then alongside it (shared lane)
            xs = np.where(f < 200, xs, xs + 8.0)
        rows.append((f, np.full(n, k), xs, np.full(n, y), np.full(n, angle), np.full(n, abs(v)), np.zeros(n)))
    cols = [np.concatenate(c) for c in zip(*rows, strict=True)]
    raw = RawStates(frame=cols[0], vehicle=cols[1], x=cols[2], y=cols[3], angle=cols[4], speed=cols[5],
                    accel=cols[6], vehicle_ids=["E0", "E1", "W0"], collisions=0)  # fmt: skip
    types = {"E0": _vtype("c", 4.5, 1.8), "E1": _vtype("c2", 4.0, 1.9), "W0": _vtype("t", 16.0, 2.5, True)}
    return raw, types


def test_build_from_known_states(tmp_path):
    cfg = SimConfig(minutes=0.2, warmup=0, seed=1)
    raw, types = _raw(cfg)
    tables = build(raw, types, geometry(cfg), cfg)
    tr, meta = tables.tracks, tables.tracks_meta
    # ids follow first appearance: W0's box (16 m, front at image x 430 - (f - 1)) is inside from frame 27,
    # E0's (4.5 m, front at -30 + 1.2 (f - 1)) from frame 30, E1's (4 m, 8 m behind E0) from frame 36.
    assert meta["id"].tolist() == [1, 2, 3]
    assert meta["initialFrame"].tolist() == [27, 30, 36]
    assert meta["class"].tolist() == ["Truck", "Car", "Car"] and meta["drivingDirection"].tolist() == [1, 2, 2]
    e0 = tr["id"] == 2
    assert tr["x"][e0][0] == pytest.approx(round(-30 + 1.2 * 29 - 4.5, 2))
    # Centre at SUMO y -7.125 -> image y0 - (-7.125) = 21.25 + 7.125; corner half a width above it.
    assert np.allclose(tr["y"][e0], 28.375 - 0.9, atol=0.006)
    assert set(tr["laneId"][e0].tolist()) == {7} and tr["xVelocity"][e0][0] == 30.0
    assert tr["width"][e0][0] == 4.5 and tr["height"][e0][0] == 1.8
    w0 = tr["id"] == 1
    assert set(tr["laneId"][w0].tolist()) == {2} and tr["xVelocity"][w0][0] == -25.0
    assert tr["x"][w0][0] == pytest.approx(430 - 26 - 0.0) and tr["frontSightDistance"][w0][0] == 412.0
    # E1 follows E0 8 m behind, then shares its lane: its track ends before the first shared frame.
    e1 = tr["id"] == 3
    assert tables.shared_lane_cuts == 1 and tr["frame"][e1][-1] == 199
    assert (tr["precedingId"][e1] == 2).all() and tr["dhw"][e1][0] == pytest.approx(8.0 - 4.5, abs=0.01)
    assert tables.recording_meta["numVehicles"] == 3 and tables.recording_meta["numTrucks"] == 1
    prefix = write_highd(tables, tmp_path, 1)
    rec = read_recording(find_recordings(prefix)[0])
    assert rec.agents.num_rows == 3 and check_highd(prefix) == []


def test_config_validation():
    with pytest.raises(SamllmError, match="lanes must be 2 or 3"):
        SimConfig(lanes=4)
    with pytest.raises(SamllmError, match="window"):
        SimConfig(window=2900)
    from samllm.cli.main import cli

    res = CliRunner().invoke(cli, ["simulate", "/tmp/never-written", "--lanes", "4"])
    assert res.exit_code == 2 and "lanes" in res.output


# --- the embedded sample (no SUMO needed) -----------------------------------------------------------


def test_sample_converts_and_is_consistent():
    files = find_recordings(SAMPLE)
    assert [f.recording_id for f in files] == ["01", "02"]
    assert all(f.tracks.name.endswith(".csv.gz") for f in files)
    assert sum(p.stat().st_size for p in SAMPLE.glob("*.gz")) < 12_000_000
    assert check_highd(SAMPLE) == []


def test_sample_has_enough_complete_lane_changes():
    s = lane_change_stats(read_recording(f) for f in find_recordings(SAMPLE))
    sc = s["sample_complete"]
    assert sc["count"] >= 60 and sc["left"] >= 10 and sc["right"] >= 10
    assert min(sc["by_carriageway"].values()) >= 15
    # Human-like changes (reference notes: median 5.4-5.5 s, 3.72 m, 0.95 m/s).
    c = s["complete"]
    assert 4.0 < c["duration_s"]["median"] < 7.0
    assert 3.4 < c["displacement_m"]["median"] < 4.0
    assert 0.7 < c["peak_lat_speed_mps"]["median"] < 1.2


def test_sample_readme_records_the_command():
    text = (SAMPLE / "README.md").read_text()
    assert "samllm simulate" in text and "--seed" in text


# --- with SUMO --------------------------------------------------------------------------------------


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.mark.slow
def test_simulation_is_deterministic_by_seed(tmp_path):
    pytest.importorskip("libsumo")
    from samllm.simulate import simulate

    cfg = SimConfig(minutes=0.5, warmup=40.0, seed=7, flow=3000.0)
    a = simulate(tmp_path / "a", cfg)
    simulate(tmp_path / "b", cfg)
    simulate(tmp_path / "c", SimConfig(minutes=0.5, warmup=40.0, seed=8, flow=3000.0))
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    assert _digest(tmp_path / "a")["01_tracks.csv"] != _digest(tmp_path / "c")["01_tracks.csv"]
    assert sorted(_digest(tmp_path / "a")) == ["01_recordingMeta.csv", "01_simulation.json", "01_tracks.csv",
                                               "01_tracksMeta.csv"]  # fmt: skip
    rec = read_recording(find_recordings(a.prefix)[0])
    assert rec.agents.num_rows == a.num_vehicles > 20 and a.collisions == 0
    assert check_highd(a.prefix) == []


def test_a_vehicle_that_vanishes_and_returns_keeps_its_first_span():
    cfg = SimConfig(minutes=0.2, warmup=0, seed=1)
    raw, types = _raw(cfg)
    keep = ~((raw.vehicle == 0) & (raw.frame >= 100) & (raw.frame < 110))  # E0 gone for 10 frames (a teleport)
    for name in ("frame", "vehicle", "x", "y", "angle", "speed", "accel"):
        setattr(raw, name, getattr(raw, name)[keep])
    tables = build(raw, types, geometry(cfg), cfg)
    e0 = tables.tracks["id"] == 2
    assert tables.tracks["frame"][e0][-1] == 99 and tables.tracks_meta["finalFrame"][1] == 99
