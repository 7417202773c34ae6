"""Simulated highD recordings: geometry and neighbour definitions, SUMO-state conversion (no SUMO needed),
the embedded sample's conformance, and, with SUMO installed, byte-for-byte determinism by seed."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from samllm.converters.highd import find_recordings, read_recording
from samllm.converters.highd_check import check_highd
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

SAMPLE = Path(__file__).resolve().parents[2] / "sample"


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


@pytest.mark.parametrize("lanes", [2, 3, 4])
def test_lane_ids_agree_with_the_converter(lanes):
    g = geometry(SimConfig(lanes=lanes))
    rng = np.random.default_rng(1)
    up, lo = np.array(g.upper_markings), np.array(g.lower_markings)
    y = np.r_[
        rng.uniform(up[0] + 0.01, up[-1], 500), up[1:-1], rng.uniform(lo[0] + 0.01, lo[-1], 500), lo[1:-1]
    ]
    d = np.r_[np.ones(500 + lanes - 1, int), np.full(500 + lanes - 1, 2)]
    src = g.lane_id(d, y)
    lanes_t = lanes_table(
        straight_lanes("S", 1, -1, [-v for v in up], (0, 420))
        + straight_lanes("S", 2, 1, [-v for v in lo], (0, 420))
    )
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
        [
            (x0 - 30.0, 30.0, -7.125, 90.0),
            (x0 - 38.0, 30.0, -7.125, 90.0),
            (x0 + cfg.window + 10.0, -25.0, 10.875, 270.0),
        ]
    ):
        xs = front0 + v * t
        if k == 1:  # 8 m behind E0 until frame 200, then alongside it (shared lane)
            xs = np.where(f < 200, xs, xs + 8.0)
        rows.append((f, np.full(n, k), xs, np.full(n, y), np.full(n, angle), np.full(n, abs(v)), np.zeros(n)))
    cols = [np.concatenate(c) for c in zip(*rows, strict=True)]
    raw = RawStates(
        frame=cols[0],
        vehicle=cols[1],
        x=cols[2],
        y=cols[3],
        angle=cols[4],
        speed=cols[5],
        accel=cols[6],
        vehicle_ids=["E0", "E1", "W0"],
        collisions=0,
    )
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
    assert meta["class"].tolist() == ["Truck", "Car", "Car"] and meta["drivingDirection"].tolist() == [
        1,
        2,
        2,
    ]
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
    with pytest.raises(SamllmError, match="lanes must be 2, 3 or 4"):
        SimConfig(lanes=5)
    with pytest.raises(SamllmError, match="window"):
        SimConfig(window=2900)
    from samllm.cli.main import cli

    res = CliRunner().invoke(cli, ["simulate", "/tmp/never-written", "--lanes", "5"])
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
    assert sorted(_digest(tmp_path / "a")) == [
        "01_recordingMeta.csv",
        "01_simulation.json",
        "01_tracks.csv",
        "01_tracksMeta.csv",
    ]
    rec = read_recording(find_recordings(a.prefix)[0])
    assert rec.agents.num_rows == a.num_vehicles > 20 and a.collisions == 0
    assert check_highd(a.prefix) == []


def test_a_vehicle_that_vanishes_and_returns_keeps_its_first_span():
    cfg = SimConfig(minutes=0.2, warmup=0, seed=1)
    raw, types = _raw(cfg)
    keep = ~(
        (raw.vehicle == 0) & (raw.frame >= 100) & (raw.frame < 110)
    )  # E0 gone for 10 frames (a teleport)
    for name in ("frame", "vehicle", "x", "y", "angle", "speed", "accel"):
        setattr(raw, name, getattr(raw, name)[keep])
    tables = build(raw, types, geometry(cfg), cfg)
    e0 = tables.tracks["id"] == 2
    assert tables.tracks["frame"][e0][-1] == 99 and tables.tracks_meta["finalFrame"][1] == 99


# --- variety settings (no SUMO needed unless marked slow) -------------------------------------------


def test_geometry_of_four_lanes():
    g = geometry(SimConfig(lanes=4, lane_width=3.5))
    assert g.upper_markings == (8.5, 12.0, 15.5, 19.0, 22.5) and g.lower_markings == (
        25.5,
        29.0,
        32.5,
        36.0,
        39.5,
    )
    d = np.array([1, 1, 1, 2, 2, 2])
    assert g.lane_id(d, np.array([9.0, 18.0, 22.4, 26.0, 33.0, 39.4])).tolist() == [2, 4, 5, 7, 9, 10]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"car_max_speed_lat": (1.2, 0.7)}, "car_max_speed_lat"),
        ({"car_accel_lat": (1.0, 0.5)}, "car_accel_lat"),
        ({"truck_accel_lat": (0.0, 0.5)}, "truck_accel_lat"),
        ({"truck_max_speed_lat": (0.0, 1.0)}, "truck_max_speed_lat"),
        ({"car_tau": (0.5,)}, "car_tau"),
        ({"truck_tau": (1.0, float("nan"))}, "truck_tau"),
        ({"car_speed_mean": 0.0}, "car_speed_mean"),
        ({"car_speed_sd": -0.1}, "car_speed_sd"),
        ({"car_speed_clip": (1.2, 0.65)}, "car_speed_clip"),
        ({"truck_speed": (22.0, 30.0)}, "truck_speed"),
        ({"lc_cooperative": (0.5, 1.5)}, "lc_cooperative"),
        ({"lc_assertive": (0.0, 2.0)}, "lc_assertive"),
        ({"truck_lc_speed_gain": (3.0, 1.0)}, "truck_lc_speed_gain"),
        ({"car_lc_speed_gain": (0.5, 30.0)}, "car_lc_speed_gain"),
        ({"position_noise": -0.1}, "position_noise"),
        ({"position_noise": 2.0}, "position_noise"),
        ({"noise_corr_s": 0.0}, "noise_corr_s"),
        ({"bottleneck_speed": 40.0}, "bottleneck_speed"),
        ({"bottleneck_speed": 8.0, "window": 2500.0}, "bottleneck_speed needs"),
        ({"right_speed_lat_factor": 0.1}, "right_speed_lat_factor"),
        ({"right_accel_lat_factor": 11.0}, "right_accel_lat_factor"),
    ],
)
def test_variety_settings_are_validated(kwargs, message):
    with pytest.raises(SamllmError, match=message):
        SimConfig(**kwargs)


def test_ranges_from_lists_become_tuples_and_as_dict_records_only_changed_new_settings():
    cfg = SimConfig(car_tau=[0.6, 1.2])
    assert cfg.car_tau == (0.6, 1.2) and hash(cfg)
    original = {
        "recording_id",
        "minutes",
        "seed",
        "lanes",
        "lane_width",
        "median",
        "flow",
        "truck_share",
        "window",
        "road_length",
        "speed_limit",
        "warmup",
        "frame_rate",
        "car_types",
        "truck_types",
    }
    assert set(SimConfig().as_dict()) == original  # a default run's XX_simulation.json is unchanged
    d = SimConfig(car_tau=(0.6, 1.2), position_noise=0.1, speed_limit_signed=False).as_dict()
    assert set(d) - original == {"car_tau", "position_noise", "speed_limit_signed"} and d["car_tau"] == [
        0.6,
        1.2,
    ]
    assert SimConfig(**d) == SimConfig(car_tau=(0.6, 1.2), position_noise=0.1, speed_limit_signed=False)


# Written by the code before the variety settings existed: the defaults must keep writing these bytes.
LEGACY_ROUTES_SHA256 = {
    (7, 1): "213ec1d91c37f4a1864283156911ac347fb350553f6d060d113b7c1c288be4cf",
    (5, 7): "aaca0b726ce445825eb3233a37a17a113b8b9e9a9b0a5c2f7c64cfa6b3f00f70",
}
LEGACY_NETWORK_SHA256 = "08b4784de0106a7cdb0a9002125a3d06f3747d747a1c357486dba7bd148c1159"
LEGACY_BUILD_SHA256 = "95d72c4d063d5fe427b9cb9dd2bd768dd20c9c91d756f2f3e81f34587eca03f5"


def test_defaults_write_the_legacy_routes_network_and_tables(tmp_path, monkeypatch):
    from samllm.simulate import demand, network

    for (_seed, rid), digest in LEGACY_ROUTES_SHA256.items():
        cfg = (
            SimConfig(minutes=0.5, warmup=40.0, seed=7, flow=3000.0)
            if rid == 1
            else SimConfig(
                lanes=2, lane_width=3.5, seed=5, minutes=1, warmup=30, truck_share=0.3, recording_id=7
            )
        )
        routes, _ = demand.write_routes(cfg, tmp_path)
        assert hashlib.sha256(routes.read_bytes()).hexdigest() == digest
    monkeypatch.setattr(network, "_sumo_binary", lambda name: "true")  # plain XML only, no netconvert
    network.write_network(SimConfig(), tmp_path)
    plain = (tmp_path / "road.nod.xml").read_bytes() + (tmp_path / "road.edg.xml").read_bytes()
    assert hashlib.sha256(plain).hexdigest() == LEGACY_NETWORK_SHA256
    cfg = SimConfig(minutes=0.2, warmup=0, seed=1)
    raw, types = _raw(cfg)
    write_highd(build(raw, types, geometry(cfg), cfg), tmp_path / "out", 1)
    data = b"".join(
        (tmp_path / "out" / f"01_{k}.csv").read_bytes() for k in ("recordingMeta", "tracksMeta", "tracks")
    )
    assert hashlib.sha256(data).hexdigest() == LEGACY_BUILD_SHA256


def test_bottleneck_network_has_a_slow_stretch_past_the_window(tmp_path, monkeypatch):
    from samllm.simulate import network

    monkeypatch.setattr(network, "_sumo_binary", lambda name: "true")
    cfg = SimConfig(bottleneck_speed=8.0, lanes=4)
    network.write_network(cfg, tmp_path)
    edges = (tmp_path / "road.edg.xml").read_text()
    assert (
        'id="Eb" from="eb" to="e1"' in edges
        and 'speed="8.0000"' in edges
        and edges.count('disallow="truck"') == 4
    )
    nodes = (tmp_path / "road.nod.xml").read_text()
    assert f'id="eb" x="{cfg.window_start + cfg.window + 100.0}"' in nodes
    assert f'id="wb" x="{cfg.road_length - cfg.bottleneck_start}"' in nodes
    assert network.edges_of("W", cfg) == ["W", "Wb"] and network.edges_of("W", SimConfig()) == ["W"]


def test_lane_change_traits_are_optional_and_leave_the_rest_of_the_demand_alone(tmp_path):
    from samllm.simulate import demand

    base = SimConfig(minutes=0.2, warmup=10.0, seed=3)
    coop = SimConfig(minutes=0.2, warmup=10.0, seed=3, lc_cooperative=(0.3, 0.9), lc_assertive=(1.0, 2.0))
    plain = demand.write_routes(base, tmp_path)[0].read_text()
    assert "lcCooperative" not in plain and "lcAssertive" not in plain
    text = demand.write_routes(coop, tmp_path)[0].read_text()
    assert text.count("lcCooperative=") == 40 and text.count("lcAssertive=") == 40
    # Without the two attributes the files are identical: the traits come from a generator of their own.
    assert re.sub(r' lc(Cooperative|Assertive)="[0-9.]+"', "", text) == plain
    rng = np.random.default_rng([3, 1])
    for t in demand.vehicle_types(coop, rng):
        assert 0.3 <= t.lc_cooperative <= 0.9 and 1.0 <= t.lc_assertive <= 2.0 and t.lc_speed_gain == 0.5
    eager = SimConfig(minutes=0.2, warmup=10.0, seed=3, truck_lc_speed_gain=(1.0, 3.0))
    types = demand.vehicle_types(eager, np.random.default_rng([3, 1]))
    assert {t.lc_speed_gain for t in types if not t.truck} == {0.5}
    assert all(1.0 <= t.lc_speed_gain <= 3.0 for t in types if t.truck)
    text = demand.write_routes(eager, tmp_path)[0].read_text()
    assert re.sub(r'lcSpeedGain="[0-9.]+"', 'lcSpeedGain="0.5"', text) == plain


def test_slow_lateral_onsets_set_lc_accel_lat_per_type_and_nothing_else(tmp_path):
    from samllm.simulate import demand

    plain = demand.write_routes(SimConfig(minutes=0.2, warmup=10.0, seed=3), tmp_path)[0].read_text()
    slow = SimConfig(minutes=0.2, warmup=10.0, seed=3, car_accel_lat=(0.2, 0.3), truck_accel_lat=(0.1, 0.15))
    types = demand.vehicle_types(slow, np.random.default_rng([3, 1]))
    assert all(0.2 <= t.accel_lat <= 0.3 for t in types if not t.truck)
    assert all(0.1 <= t.accel_lat <= 0.15 for t in types if t.truck)
    text = demand.write_routes(slow, tmp_path)[0].read_text()
    values = [float(v) for v in re.findall(r'lcAccelLat="([0-9.]+)"', text)]
    assert len(values) == 40 and max(values) <= 0.3
    # Only the lateral accelerations differ: the draws keep their order, the rest of the demand is the same.
    assert re.sub(r'lcAccelLat="[0-9.]+"', "", text) == re.sub(r'lcAccelLat="[0-9.]+"', "", plain)
    assert "car_accel_lat" in slow.as_dict() and "car_accel_lat" not in SimConfig().as_dict()


def test_noise_has_the_requested_std_and_correlation():
    from samllm.simulate.noise import correlated_noise

    fps = 25.0
    for std, corr_s in ((0.05, 0.3), (0.15, 1.0), (0.2, 1.5)):
        v = correlated_noise(np.random.default_rng(1), 400_000, std, corr_s * fps)
        assert v.std() == pytest.approx(std, rel=0.1) and abs(v.mean()) < 0.1 * std
        # Gaussian autocorrelation exp(-(lag / corr)^2): e^-1 at the correlation time itself.
        for lag in (int(corr_s * fps), int(corr_s * fps) + 1, 2 * int(corr_s * fps)):
            rho = np.corrcoef(v[:-lag], v[lag:])[0, 1]
            assert rho == pytest.approx(np.exp(-((lag / (corr_s * fps)) ** 2)), abs=0.03)
        # Smooth: frame-to-frame steps are much smaller than the noise itself (no per-frame jumps).
        assert np.diff(v).std() < 0.35 * std
    v = correlated_noise(np.random.default_rng(2), 400_000, 0.1, 25.0)
    assert np.corrcoef(v[:-25], v[25:])[0, 1] == pytest.approx(np.exp(-1), abs=0.03)
    a = correlated_noise(np.random.default_rng(5), 100, 0.1, 12.5)
    assert np.array_equal(a, correlated_noise(np.random.default_rng(5), 100, 0.1, 12.5))
    assert len(correlated_noise(np.random.default_rng(5), 0, 0.1, 12.5)) == 0


def test_noise_goes_on_positions_not_velocities():
    cfg = SimConfig(minutes=0.2, warmup=0, seed=1)
    noisy = SimConfig(minutes=0.2, warmup=0, seed=1, position_noise=0.1, noise_corr_s=0.4)
    raw, types = _raw(cfg)
    clean = build(raw, types, geometry(cfg), cfg).tracks
    a = build(raw, types, geometry(noisy), noisy)
    b = build(raw, types, geometry(noisy), noisy)
    assert all(np.array_equal(a.tracks[k], b.tracks[k]) for k in a.tracks)  # same config, same noise
    tr = a.tracks
    e0, e0_clean = tr["id"] == 2, clean["id"] == 2
    dy = tr["y"][e0] - np.median(clean["y"][e0_clean])
    assert 0.05 < dy.std() < 0.15 and np.abs(dy).max() < 0.6
    assert set(tr["yVelocity"][e0].tolist()) == {0.0} and set(tr["xVelocity"][e0].tolist()) == {30.0}
    assert set(tr["laneId"][e0].tolist()) == {7}
    other = SimConfig(minutes=0.2, warmup=0, seed=2, position_noise=0.1, noise_corr_s=0.4)
    assert not np.array_equal(build(raw, types, geometry(other), other).tracks["y"], tr["y"])


def _in(r: tuple[float, float], lo: float, hi: float) -> bool:
    return lo <= r[0] <= r[1] <= hi


def test_varied_config_is_deterministic_and_stays_in_its_ranges():
    from samllm.simulate.config import KMH
    from samllm.simulate.variety import describe, varied_config

    assert varied_config(31, 7031) == varied_config(31, 7031)
    assert varied_config(31, 7031) != varied_config(31, 7032)
    cfgs = [
        varied_config(1 + k % 99, seed, minutes=2.0, window=1000.0, road_length=4000.0)
        for k, seed in enumerate(range(200))
    ]
    for c in cfgs:
        assert c.lanes in (2, 3, 4) and 3.0 <= c.lane_width <= 3.9 and 2.0 <= c.median <= 4.0
        kmh = round(c.speed_limit / KMH)
        assert (kmh in (80, 100, 120, 130, 160)) if c.speed_limit_signed else kmh == 200
        assert 1200 <= c.flow <= 4500 and 0.1 <= c.truck_share <= 0.45
        assert c.bottleneck_speed == 0 or 5.0 <= c.bottleneck_speed <= 10.0
        assert _in(c.car_max_speed_lat, 0.3, 1.3) and _in(c.truck_max_speed_lat, 0.3, 1.0)
        assert _in(c.car_tau, 0.5, 1.55) and _in(c.truck_tau, 0.8, 1.9)
        assert (
            _in(c.truck_speed, 18.0, 26.5)
            and _in(c.lc_cooperative, 0.2, 1.0)
            and _in(c.lc_assertive, 0.8, 2.7)
        )
        assert _in(c.car_lc_speed_gain, 0.3, 1.5) and _in(c.truck_lc_speed_gain, 1.5, 6.0)
        assert 0.05 <= c.position_noise <= 0.2 and 0.3 <= c.noise_corr_s <= 1.5
        assert _in(c.car_accel_lat, 0.15, 1.2) and _in(c.truck_accel_lat, 0.1, 1.0)
        mean_speed = c.car_speed_mean * c.speed_limit
        assert 22.0 <= mean_speed <= 41.0 and c.car_speed_clip[1] * c.speed_limit <= 50.0 + 1e-6
        assert c.minutes == 2.0 and c.window == 1000.0 and describe(c)
    # Every option is used: four-lane roads, unlimited roads, bottlenecks, the lowest lateral speeds.
    assert 0.12 < np.mean([c.lanes == 4 for c in cfgs]) < 0.3
    assert any(not c.speed_limit_signed for c in cfgs) and any(c.bottleneck_speed for c in cfgs)
    assert (
        min(c.car_max_speed_lat[0] for c in cfgs) < 0.35
        and max(c.car_max_speed_lat[1] for c in cfgs) > 1.2
        and min(c.car_tau[0] for c in cfgs) < 0.55
    )
    # On a road too short for it, no bottleneck is drawn.
    assert all(varied_config(1, s, road_length=1000.0, window=420.0).bottleneck_speed == 0 for s in range(50))


def test_varied_cli_refuses_options_it_draws_itself():
    from samllm.cli.main import cli

    res = CliRunner().invoke(
        cli, ["simulate", "/tmp/never-written", "--varied", "--lanes", "2", "--flow", "900"]
    )
    assert res.exit_code == 2 and "--flow" in res.output and "--lanes" in res.output


@pytest.mark.slow
def test_four_lane_noisy_simulation_converts(tmp_path):
    pytest.importorskip("libsumo")
    from samllm.converters.highd_check import inspect_highd
    from samllm.simulate import simulate

    cfg = SimConfig(
        minutes=0.5,
        warmup=40.0,
        seed=11,
        lanes=4,
        lane_width=3.3,
        flow=3200.0,
        truck_share=0.3,
        position_noise=0.1,
        noise_corr_s=0.6,
        lc_cooperative=(0.3, 0.9),
        lc_assertive=(1.0, 2.0),
        car_max_speed_lat=(0.4, 0.9),
        car_tau=(0.6, 1.1),
        speed_limit=120 * 3.6**-1,
    )
    res = simulate(tmp_path, cfg)
    rec = read_recording(find_recordings(res.prefix)[0])
    lanes = rec.lanes.to_pylist()
    assert sorted(r["lane_id"] for r in lanes if r["carriageway"] == 1) == [1, 2, 3, 4]
    assert sorted(r["lane_id"] for r in lanes if r["carriageway"] == 2) == [1, 2, 3, 4]
    assert rec.agents.num_rows == res.num_vehicles > 20 and res.collisions == 0
    assert inspect_highd(res.prefix).errors == []
    settings = (tmp_path / "01_simulation.json").read_text()
    assert '"position_noise": 0.1' in settings and '"lanes": 4' in settings


@pytest.mark.slow
def test_varied_cli_simulates(tmp_path):
    pytest.importorskip("libsumo")
    from samllm.cli.main import cli

    args = [
        "simulate",
        str(tmp_path),
        "--varied",
        "--seed",
        "7052",
        "--recording-id",
        "52",
        "--minutes",
        "0.3",
        "--warmup",
        "0",
        "--window",
        "1000",
        "--road-length",
        "4000",
    ]
    res = CliRunner().invoke(cli, args)  # nobody drives 1.5 km (to the window) in 18 s
    assert res.exit_code != 0 and "no vehicle was inside the visible window" in str(res.exception)
    args[args.index("--warmup") + 1] = "70"
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    assert "varied settings (seed 7052)" in res.output and (tmp_path / "52_tracks.csv").is_file()
    assert check_highd(tmp_path) == []


def test_noise_adds_no_lane_change_and_no_box_intersection():
    from samllm.simulate.noise import correlated_noise, shape_noise

    rng = np.random.default_rng(3)
    n = 500
    # One vehicle drifting slowly (0.25 m/s) across the marking at 0 under strong, fast noise: once across.
    y = np.linspace(-1.0, 1.0, n)
    nx, ny = correlated_noise(rng, n, 0.2, 5.0), correlated_noise(rng, n, 0.2, 5.0)
    frame = np.arange(n)
    sx, sy = shape_noise(
        nx,
        ny,
        0.2,
        frame,
        np.ones(n, int),
        np.zeros(n),
        np.full(n, 4.5),
        y,
        np.full(n, 1.8),
        np.array([-3.75, 0.0, 3.75]),
    )
    assert np.sum(np.diff(np.sign(y + sy)) != 0) == 1
    assert np.abs(np.diff(sy)).max() <= np.abs(np.diff(ny)).max() + 0.01  # still smooth: no jumps
    assert np.abs(sy).max() <= 0.5 + 1e-9 and sy[:50].std() > 0.05  # full noise away from the marking
    # Two vehicles side by side (overlapping along the road), 0.3 m apart across it: never intersect.
    f2 = np.r_[frame, frame]
    y2 = np.r_[
        np.full(n, -1.9), np.full(n, 0.2)
    ]  # widths 1.8 and 2.0: lateral gap 0.2 - 0.9 + 1.9 - 1.0 = 0.2
    x2 = np.r_[np.zeros(n), np.full(n, 1.0)]
    n2x, n2y = np.r_[nx, nx[::-1]], np.r_[ny, -ny]  # opposite noise: the worst case
    sx2, sy2 = shape_noise(
        n2x,
        n2y,
        0.2,
        f2,
        np.ones(2 * n, int),
        x2,
        np.full(2 * n, 4.5),
        y2,
        np.r_[np.full(n, 1.8), np.full(n, 2.0)],
        np.array([-3.75, 0.0, 3.75]),
    )
    lat_gap = (y2[n:] + sy2[n:] - 1.0) - (y2[:n] + sy2[:n] + 0.9)
    assert lat_gap.min() >= 0.02 and np.abs(sy2).max() > 0.05


def _peak_lateral_speeds(rec) -> dict[str, list[float]]:
    """Per lane change: the peak lateral speed (m/s) within 3 s of its crossing, by direction."""
    t = rec.tracks.sort_by([("agent_id", "ascending"), ("frame", "ascending")])
    agent = np.asarray(t.column("agent_id"))
    lane = np.array([-1 if v is None else v for v in t.column("lane_id").to_pylist()])
    vx = np.asarray(t.column("vx"))
    vy = np.asarray(t.column("vy"))
    time = np.asarray(t.column("t"))
    out: dict[str, list[float]] = {"left": [], "right": []}
    for i in np.flatnonzero((agent[1:] == agent[:-1]) & (lane[1:] != lane[:-1]) & (lane[:-1] > 0)):
        if lane[i + 1] <= 0:
            continue
        near = (agent == agent[i]) & (np.abs(time - time[i]) <= 3.0)
        toward_left = vy[near] * np.sign(vx[near])
        if lane[i + 1] > lane[i]:
            out["left"].append(float(toward_left.max()))
        else:
            out["right"].append(float(-toward_left.min()))
    return out


@pytest.mark.slow
def test_right_changes_get_their_own_lateral_dynamics(tmp_path):
    pytest.importorskip("libsumo")
    from samllm.simulate import simulate

    # Every type moves sideways at 0.5 m/s; right moves at 1.6 times that: ~0.8 m/s at their peak.
    common = dict(
        minutes=1.5,
        warmup=40.0,
        seed=5,
        flow=3200.0,
        car_max_speed_lat=(0.5, 0.5),
        truck_max_speed_lat=(0.5, 0.5),
        right_speed_lat_factor=1.6,
        right_accel_lat_factor=2.0,
    )
    res = simulate(tmp_path, SimConfig(**common))
    peaks = _peak_lateral_speeds(read_recording(find_recordings(res.prefix)[0]))
    assert len(peaks["left"]) >= 5 and len(peaks["right"]) >= 5, peaks
    # Measured: every left peak 0.50, every right peak 0.80 m/s (10th-90th percentile).
    assert np.percentile(peaks["left"], 90) <= 0.52 and np.percentile(peaks["left"], 10) >= 0.45
    assert 0.77 <= np.percentile(peaks["right"], 10) and np.percentile(peaks["right"], 90) <= 0.83
    settings = (tmp_path / "01_simulation.json").read_text()
    assert '"right_speed_lat_factor": 1.6' in settings and '"right_moves_boosted": ' in settings
    assert check_highd(res.prefix) == []
    # Off (both factors 1): right changes move as fast as left ones, and the settings record nothing new.
    plain = simulate(
        tmp_path / "plain",
        SimConfig(**{**common, "right_speed_lat_factor": 1.0, "right_accel_lat_factor": 1.0}),
    )
    peaks = _peak_lateral_speeds(read_recording(find_recordings(plain.prefix)[0]))
    assert np.percentile(peaks["right"], 90) <= 0.52
    assert "right_" not in (tmp_path / "plain" / "01_simulation.json").read_text()


def test_varied_cli_takes_the_right_change_factors_on_top_and_validates_them():
    from samllm.cli.main import cli

    res = CliRunner().invoke(
        cli, ["simulate", "/tmp/never-written", "--varied", "--right-speed-lat-factor", "0.1"]
    )
    assert res.exit_code != 0 and "right_speed_lat_factor must be 0.2-5" in res.output + str(res.exception)
    assert not Path("/tmp/never-written").exists()


def test_right_change_dynamics_switch_on_at_onset_and_back_when_the_move_stops():
    """`_RightChanges` without SUMO: the per-vehicle settings it sends for a lateral-speed sequence."""
    from types import SimpleNamespace

    from samllm.simulate.sumo_run import _RightChanges

    calls: list[tuple] = []
    fake = SimpleNamespace(
        vehicle=SimpleNamespace(
            setMaxSpeedLat=lambda vid, v: calls.append(("speed", vid, round(v, 4))),
            setParameter=lambda vid, key, value: calls.append((key, vid, value)),
        )
    )
    t = VehicleType("car00", False, 4.5, 1.8, 70.0, 2.0, 4.0, 1.0, 2.5, 0.5, 0.3, 0.7)
    right = _RightChanges(fake, SimConfig(right_speed_lat_factor=1.6, right_accel_lat_factor=3.0), {"E1": t})
    # SUMO's lateral speed is + to the left: a left move and in-lane wander (< 0.1 m/s right) change nothing.
    for v in (0.4, -0.05, -0.09):
        right.update("E1", v)
    assert calls == [] and right.started == 0
    right.update("E1", -0.15)  # a right move starts
    assert calls == [("speed", "E1", 0.8), ("laneChangeModel.lcAccelLat", "E1", "0.9000")]
    right.update("E1", -0.6)  # still moving right: nothing new
    right.update("unknown", -0.5)  # not in the routes' types: left alone
    assert len(calls) == 2 and right.started == 1
    right.update("E1", -0.01)  # stopped: the type's own values come back
    assert calls[2:] == [("speed", "E1", 0.5), ("laneChangeModel.lcAccelLat", "E1", "0.3000")]
    right.update("E1", -0.2)
    right.forget("E1")  # left the road mid-move: nothing is sent to a vehicle that is gone
    assert right.started == 2 and len(calls) == 6 and not right.active
