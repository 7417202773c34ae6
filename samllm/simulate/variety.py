"""Varied simulation settings: one recording's road, demand and drivers drawn from ranges aimed at real data.

A corpus simulated with the defaults is too uniform for a model that must work on real traffic: every
lane change has about the same lateral speed, every road three 3.75 m lanes at 130 km/h, positions are
noise-free. `varied_config(recording_id, seed)` draws one recording's settings from the ranges below,
with numpy seeded by `seed` alone, so the same arguments give the same `SimConfig` (and, since SUMO is
seeded with `seed` too, the same files). Real figures are from highD and LC-LLM's real scenes; "sim" is
today's default simulation (reference notes).

Per setting, the range drawn per recording, then (after "aim:") the real figure it aims at:

- lanes: 2 (35 %), 3 (45 %), 4 (20 %) per direction; aim: 17 % of LC-LLM scenes are on four-lane roads
- lane_width: 3.0-3.9 m; aim: German motorways 3.5-3.75 m, narrower at road works; highD's markings vary
- median: 2.0-4.0 m; aim: highD's medians vary by location
- speed limit: 80, 100, 120, 130, 160 km/h or none (10/15/20/20/10/25 %); none: edge speed 200 km/h,
  recordingMeta speedLimit -1; aim: highD has limited and unlimited sections
- car desired speed: mean 22-25 (80), 26-30 (100), 29-34 (120), 31-36 (130), 33-39 (160), 33-41 (none) m/s; sd
  2.5-5 m/s; clipped at mean ± 2.5 sd and 50 m/s; aim: real vx median 25.4 m/s (22.2-33.5), right changers
  31.4; sim 22.5 (21.6-24.7)
- truck desired speed: from 18-22.5 m/s to 3-7 m/s more (at most 26.5); aim: trucks drive 70-95 km/h; the
  spread lets trucks overtake trucks (46 % of real LC-LLM targets are trucks)
- truck_share: 0.10-0.45; aim: 46 % of real LC-LLM targets are trucks (sim default 0.2)
- flow: 700-1600 veh/h per lane times lanes, within 1200-4500 veh/h per direction (SUMO inserts at most ~1300
  veh/h per lane); aim: real keep-lane distance to the vehicle ahead median 37 m, sim 73 m
- bottleneck: 20 %: a slow stretch (5-10 m/s) 100 m past the window, with flow at least 1200 veh/h per lane;
  aim: congested and slow flow as well as free flow: at ~6 m/s the window sees a queue's tail (median 18, p5 3
  m/s), at ~4 m/s a jam (median 2.4 m/s)
- car maxSpeedLat: from 0.30-0.55 m/s to 0.45-0.8 m/s more (at most 1.3); aim: real vy at the sample time
  median 0.54 m/s (p25 0.20, p95 1.14), sim 0.79 (0.35-1.01); peak 0.4-1.2 m/s, durations 4-9 s
- truck maxSpeedLat: from 0.30-0.50 m/s to 0.25-0.5 m/s more (at most 1.0); aim: trucks change lanes slower
- car lcAccelLat: from 0.15-0.35 m/s^2 to 0.15-0.5 more (at most 1.2); truck: from 0.10-0.25 to 0.10-0.35 more
  (at most 1.0); aim: lane changes that start slowly, so the decision (a slower leader, a free gap) comes
  seconds before most of the lateral motion (real right changes: median vy 0.14 m/s at the scene time); the
  reference setting 0.6-1.2 reaches full lateral speed within about a second
- car tau: from 0.5-0.85 s to 0.3-0.7 s more; aim: closer headways (real 37 m vs sim 73 m)
- truck tau: from 0.8-1.3 s to 0.3-0.6 s more; aim: the same
- lcCooperative: from 0.2-0.8 to 0.2-0.6 more (at most 1); aim: drivers differ in making room for others
  (SUMO's default is 1 for all)
- lcAssertive: from 0.8-1.2 to 0.3-1.5 more; aim: cut-ins into smaller gaps (closer headways at lane changes)
- car lcSpeedGain: from 0.3-0.7 to 0.2-0.8 more; aim: drivers differ in eagerness to overtake (reference: 0.5
  for all)
- truck lcSpeedGain: from 1.5-3 to 1-3 more; aim: trucks overtaking trucks: 46 % of real LC-LLM targets are
  trucks; 2-min trial runs still give only 6-8 % (0.5 for all, or this range)
- position_noise: 0.05-0.20 m; aim: real keep-lane lateral jitter of the 2 s history ±0.15 m (p5-p95), sim
  ±0.05 m
- noise_corr_s: 0.3-1.5 s; aim: a tracker's error drifts over a few frames to seconds, it does not jump per
  frame

Speeds, car-following, lane-change traits and noise are drawn per recording as ranges; within a
recording each of the 20 car and 20 truck types draws its own value from the range (demand.py).
"""

from __future__ import annotations

import numpy as np

from samllm.simulate.config import BOTTLENECK_MIN_LENGTH, BOTTLENECK_OFFSET, KMH, SimConfig

VARIETY_STREAM = 0x76617279  # "vary": the generator of the settings, apart from the demand's and SUMO's
LANES = (2, 3, 4)
LANES_P = (0.35, 0.45, 0.20)
LIMITS_KMH = (80, 100, 120, 130, 160, None)  # None: no speed limit
LIMITS_P = (0.10, 0.15, 0.20, 0.20, 0.10, 0.25)
NO_LIMIT_KMH = 200.0  # the edge speed of an unlimited road: it only scales the desired-speed factors
CAR_SPEED_MEAN = {
    80: (22.0, 25.0),
    100: (26.0, 30.0),
    120: (29.0, 34.0),
    130: (31.0, 36.0),
    160: (33.0, 39.0),
    None: (33.0, 41.0),
}  # m/s, the range the recording's mean car desired speed is drawn from
CAR_SPEED_MAX = 50.0  # m/s
BOTTLENECK_P = 0.20
# m/s. SUMO inserts at most ~1150-1300 veh/h per lane here (departSpeed "max"), and the slow stretch's
# capacity only falls below that under ~7 m/s: faster ones only slow the window's downstream end.
BOTTLENECK_SPEED = (5.0, 10.0)
BOTTLENECK_MIN_FLOW_PER_LANE = 1200.0  # veh/h: demand at SUMO's insertion capacity, so a queue can form
FLOW_PER_LANE = (700.0, 1600.0)  # veh/h
FLOW = (1200.0, 4500.0)  # veh/h per direction
# m/s^2, SL2015 lcAccelLat: (min range, extra range) of `_span`. Low values make the lateral speed build up
# over seconds, so a lane change's first seconds barely move sideways (real scenes: right changes' median vy
# 0.14 m/s with a median offset of 2.8 m at +4 s), instead of reaching full lateral speed within ~1 s.
CAR_ACCEL_LAT_LO, CAR_ACCEL_LAT_EXTRA = (0.15, 0.35), (0.15, 0.5)
TRUCK_ACCEL_LAT_LO, TRUCK_ACCEL_LAT_EXTRA = (0.10, 0.25), (0.10, 0.35)


def _span(
    rng: np.random.Generator, lo: tuple[float, float], extra: tuple[float, float], cap: float
) -> tuple[float, float]:
    """A (min, max) range: min uniform in `lo`, max = min + uniform in `extra`, at most `cap`; 3 decimals."""
    a = float(rng.uniform(*lo))
    b = min(a + float(rng.uniform(*extra)), cap)
    return round(a, 3), round(max(a, b), 3)


def _round_down(v: float, digits: int) -> float:
    """`v` rounded down to `digits` decimals (so a rounded upper bound stays a bound)."""
    return float(np.floor(v * 10**digits) / 10**digits)


def varied_config(
    recording_id: int,
    seed: int,
    minutes: float = 15.0,
    window: float = 420.0,
    road_length: float = 3000.0,
    warmup: float = 300.0,
) -> SimConfig:
    """One recording's settings drawn from the ranges in the module docstring.

    Args:
        recording_id: highD recording number (1-99).
        seed: seeds the draws here and the simulation (`SimConfig.seed`); same seed, same settings.
        minutes, window, road_length, warmup: as in `SimConfig` (not drawn). A bottleneck needs 300 m of
            road after the window; on a shorter road none is drawn.

    Returns:
        The `SimConfig` (validated).
    """
    rng = np.random.default_rng([VARIETY_STREAM, seed])
    # Drawn in this order (road and demand, then drivers and noise): the same seed gives the same settings.
    road = _draw_road(rng, road_length, window)
    drivers = _draw_drivers(rng)
    return SimConfig(
        recording_id=recording_id,
        minutes=minutes,
        seed=seed,
        window=window,
        road_length=road_length,
        warmup=warmup,
        **road,
        **drivers,
    )


def _draw_road(rng: np.random.Generator, road_length: float, window: float) -> dict:
    """SimConfig fields of the road and its demand: lanes, widths (m), limit (m/s), speeds, flow and
    bottleneck."""
    lanes = int(rng.choice(LANES, p=LANES_P))
    lane_width = round(float(rng.uniform(3.0, 3.9)), 2)
    median = round(float(rng.uniform(2.0, 4.0)), 2)
    limit_kmh = LIMITS_KMH[int(rng.choice(len(LIMITS_KMH), p=LIMITS_P))]
    limit = round((NO_LIMIT_KMH if limit_kmh is None else float(limit_kmh)) * KMH, 4)  # m/s, as recorded
    car_mean = float(rng.uniform(*CAR_SPEED_MEAN[limit_kmh]))  # m/s
    car_sd = float(rng.uniform(2.5, 5.0))  # m/s
    clip = (max(0.3, (car_mean - 2.5 * car_sd) / limit), min(car_mean + 2.5 * car_sd, CAR_SPEED_MAX) / limit)
    truck_speed = _span(rng, (18.0, 22.5), (3.0, 7.0), 26.5)
    truck_share = round(float(rng.uniform(0.10, 0.45)), 3)
    flow = float(np.clip(rng.uniform(*FLOW_PER_LANE) * lanes, *FLOW))
    bottleneck = 0.0
    if rng.random() < BOTTLENECK_P:
        bottleneck = round(float(rng.uniform(*BOTTLENECK_SPEED)), 2)
        flow = float(np.clip(max(flow, BOTTLENECK_MIN_FLOW_PER_LANE * lanes), *FLOW))
    # Leave room for the slow stretch (SimConfig's check); on a short road no bottleneck is used.
    if (road_length - window) / 2 - BOTTLENECK_OFFSET < BOTTLENECK_MIN_LENGTH:
        bottleneck = 0.0
    return {
        "lanes": lanes,
        "lane_width": lane_width,
        "median": median,
        "flow": round(flow, -1),
        "truck_share": truck_share,
        "speed_limit": limit,
        "speed_limit_signed": limit_kmh is not None,
        "car_speed_mean": round(car_mean / limit, 4),
        "car_speed_sd": round(car_sd / limit, 4),
        "car_speed_clip": (round(clip[0], 4), _round_down(clip[1], 4)),
        "truck_speed": truck_speed,
        "bottleneck_speed": bottleneck,
    }


def _draw_drivers(rng: np.random.Generator) -> dict:
    """SimConfig fields of the drivers (lateral speeds m/s, headways s, lane-change manners) and the noise."""
    return {
        "car_max_speed_lat": _span(rng, (0.30, 0.55), (0.45, 0.8), 1.3),
        "truck_max_speed_lat": _span(rng, (0.30, 0.50), (0.25, 0.5), 1.0),
        "car_tau": _span(rng, (0.5, 0.85), (0.3, 0.7), 5.0),
        "truck_tau": _span(rng, (0.8, 1.3), (0.3, 0.6), 5.0),
        "lc_cooperative": _span(rng, (0.2, 0.8), (0.2, 0.6), 1.0),
        "lc_assertive": _span(rng, (0.8, 1.2), (0.3, 1.5), 10.0),
        "car_lc_speed_gain": _span(rng, (0.3, 0.7), (0.2, 0.8), 20.0),
        "truck_lc_speed_gain": _span(rng, (1.5, 3.0), (1.0, 3.0), 20.0),
        "position_noise": round(float(rng.uniform(0.05, 0.20)), 3),
        "noise_corr_s": round(float(rng.uniform(0.3, 1.5)), 3),
        # Drawn last, so every earlier setting of a seed stays what it was before these existed.
        "car_accel_lat": _span(rng, CAR_ACCEL_LAT_LO, CAR_ACCEL_LAT_EXTRA, 1.2),
        "truck_accel_lat": _span(rng, TRUCK_ACCEL_LAT_LO, TRUCK_ACCEL_LAT_EXTRA, 1.0),
    }


def describe(cfg: SimConfig) -> str:
    """A one-line summary of the drawn settings (for logs): road, limit, demand, lateral speeds, noise."""
    limit = f"{cfg.speed_limit / KMH:.0f} km/h" if cfg.speed_limit_signed else "no limit"
    slow = f", bottleneck {cfg.bottleneck_speed:g} m/s" if cfg.bottleneck_speed else ""
    return (
        f"{cfg.lanes} lanes x {cfg.lane_width:g} m, {limit}{slow}, {cfg.flow:g} veh/h, "
        f"{cfg.truck_share:.0%} trucks, "
        f"car v_lat {cfg.car_max_speed_lat[0]:g}-{cfg.car_max_speed_lat[1]:g} m/s, car tau "
        f"{cfg.car_tau[0]:g}-{cfg.car_tau[1]:g} s, noise {cfg.position_noise:g} m / {cfg.noise_corr_s:g} s"
    )
