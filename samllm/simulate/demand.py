"""Traffic demand of a simulated recording: heterogeneous vehicle types and seeded random arrivals.

Everything random here comes from one `numpy.random.Generator` seeded by the recording's seed, so the
routes file (and with SUMO's own `--seed` the whole run) is the same for the same seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from samllm.simulate.config import MAX_TRUCK_SPEED, SimConfig
from samllm.simulate.network import EDGE_EAST, EDGE_WEST, edges_of

LC_STREAM = 0x6C63  # "lc": the generator of the optional SL2015 traits, apart from the demand's


@dataclass(frozen=True)
class VehicleType:
    """One SUMO vType (lengths and widths in m, speeds in m/s, accelerations in m/s^2)."""

    id: str
    truck: bool
    length: float
    width: float
    max_speed: float
    accel: float
    decel: float
    tau: float
    min_gap: float
    max_speed_lat: float
    accel_lat: float
    min_gap_lat: float
    lc_cooperative: float | None = None  # SL2015 lcCooperative (0-1); None: not written (SUMO's 1.0)
    lc_assertive: float | None = None  # SL2015 lcAssertive (> 0); None: not written (SUMO's 1.0)
    lc_speed_gain: float = 0.5  # SL2015 lcSpeedGain: eagerness to change lanes for speed (reference 0.5)


def vehicle_types(cfg: SimConfig, rng: np.random.Generator) -> list[VehicleType]:
    """`cfg.car_types` car and `cfg.truck_types` truck types with sampled dimensions and driver traits.

    Sizes are in highD's range (cars 3.9-5.1 x 1.7-2.05 m, trucks 11-18.5 x 2.45-2.6 m); lateral speeds
    in `cfg.car_max_speed_lat` / `cfg.truck_max_speed_lat` (default 0.7-1.2 / 0.7-1.1 m/s) and a lateral
    gap of at least 0.6 m give human-like sublane lane changes (reference notes); time headways in
    `cfg.car_tau` / `cfg.truck_tau`. Values are rounded to cm so highD's constant box sizes come out exact.

    The SL2015 `lcCooperative` / `lcAssertive` / `lcSpeedGain` values, when configured, come from a
    generator of their own (seeded by seed, recording_id and `LC_STREAM`): drawing them from `rng` would
    shift every later draw (types, arrivals), so switching them on would change the whole demand rather
    than the drivers.
    """
    lc_rng = np.random.default_rng([cfg.seed, cfg.recording_id, LC_STREAM])

    def lc_traits(speed_gain: tuple[float, float] | None) -> dict[str, Any]:
        coop = round(float(lc_rng.uniform(*cfg.lc_cooperative)), 2) if cfg.lc_cooperative else None
        asrt = round(float(lc_rng.uniform(*cfg.lc_assertive)), 2) if cfg.lc_assertive else None
        gain = round(float(lc_rng.uniform(*speed_gain)), 2) if speed_gain else 0.5
        return {"lc_cooperative": coop, "lc_assertive": asrt, "lc_speed_gain": gain}

    types = []
    for k in range(cfg.car_types):
        types.append(
            VehicleType(
                id=f"car{k:02d}",
                truck=False,
                length=round(rng.uniform(3.9, 5.1), 2),
                width=round(rng.uniform(1.7, 2.05), 2),
                max_speed=70.0,
                accel=round(rng.uniform(1.8, 2.8), 2),
                decel=round(rng.uniform(3.5, 4.5), 2),
                tau=round(rng.uniform(*cfg.car_tau), 2),
                min_gap=round(rng.uniform(2.0, 3.0), 2),
                max_speed_lat=round(rng.uniform(*cfg.car_max_speed_lat), 2),
                accel_lat=round(rng.uniform(*cfg.car_accel_lat), 2),
                min_gap_lat=round(rng.uniform(0.6, 0.9), 2),
                **lc_traits(cfg.car_lc_speed_gain),
            )
        )
    for k in range(cfg.truck_types):
        types.append(
            VehicleType(
                id=f"truck{k:02d}",
                truck=True,
                length=round(rng.uniform(11.0, 18.5), 2),
                width=round(rng.uniform(2.45, 2.6), 2),
                max_speed=MAX_TRUCK_SPEED,
                accel=round(rng.uniform(0.6, 1.1), 2),
                decel=round(rng.uniform(2.5, 3.5), 2),
                tau=round(rng.uniform(*cfg.truck_tau), 2),
                min_gap=round(rng.uniform(2.5, 3.5), 2),
                max_speed_lat=round(rng.uniform(*cfg.truck_max_speed_lat), 2),
                accel_lat=round(rng.uniform(*cfg.truck_accel_lat), 2),
                min_gap_lat=round(rng.uniform(0.6, 0.9), 2),
                **lc_traits(cfg.truck_lc_speed_gain),
            )
        )
    return types


def write_routes(cfg: SimConfig, workdir: Path) -> tuple[Path, dict[str, VehicleType]]:
    """Write `workdir/demand.rou.xml`: types, then vehicles in departure order.

    Arrivals per direction are a Poisson process of rate `cfg.flow` per hour over warm-up plus
    recording; each vehicle draws its type (truck with probability `cfg.truck_share`) and a desired
    speed (cars a speed factor N(`car_speed_mean`, `car_speed_sd`) on the limit, clipped to
    `car_speed_clip`, default N(0.9, 0.1) in 0.65-1.2; trucks uniformly in `truck_speed`, default
    22-25.5 m/s, otherwise every truck drives exactly at its limit), and enters on a random allowed lane.
    (Entering on the lane shares measured downstream was tried: it did not balance left and right
    changes in the window and gave fewer of them.)

    Returns:
        The routes file and vehicle id -> its type.
    """
    rng = np.random.default_rng([cfg.seed, cfg.recording_id])
    types = vehicle_types(cfg, rng)
    cars = [t for t in types if not t.truck]
    trucks = [t for t in types if t.truck]
    end = cfg.warmup + cfg.minutes * 60.0
    vehicles = []
    for edge in (EDGE_EAST, EDGE_WEST):
        n = int(end * cfg.flow / 3600.0 * 1.5) + 20
        departs = np.cumsum(rng.exponential(3600.0 / cfg.flow, n))
        departs = departs[departs < end]
        is_truck = rng.random(len(departs)) < cfg.truck_share
        car_pick = rng.integers(0, len(cars), len(departs))
        truck_pick = rng.integers(0, len(trucks), len(departs))
        car_factor = np.clip(
            rng.normal(cfg.car_speed_mean, cfg.car_speed_sd, len(departs)), *cfg.car_speed_clip
        )
        truck_speed = rng.uniform(*cfg.truck_speed, len(departs))
        for i, t in enumerate(departs):
            vtype = trucks[truck_pick[i]] if is_truck[i] else cars[car_pick[i]]
            factor = truck_speed[i] / cfg.speed_limit if is_truck[i] else car_factor[i]
            vehicles.append((round(float(t), 2), edge, i, vtype, round(float(factor), 4)))
    vehicles.sort(key=lambda v: (v[0], v[1], v[2]))
    lines = ["<routes>"]
    lines += [_vtype_xml(t) for t in types]
    lines.append(f'  <route id="r{EDGE_EAST}" edges="{" ".join(edges_of(EDGE_EAST, cfg))}"/>')
    lines.append(f'  <route id="r{EDGE_WEST}" edges="{" ".join(edges_of(EDGE_WEST, cfg))}"/>')
    by_id: dict[str, VehicleType] = {}
    for depart, edge, i, vtype, factor in vehicles:
        vid = f"{edge}{i}"
        by_id[vid] = vtype
        lines.append(
            f'  <vehicle id="{vid}" type="{vtype.id}" route="r{edge}" depart="{depart:.2f}" '
            f'departLane="random" departSpeed="max" departPosLat="center" speedFactor="{factor}"/>'
        )
    lines.append("</routes>")
    path = workdir / "demand.rou.xml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path, by_id


def _vtype_xml(t: VehicleType) -> str:
    """A vehicle type's `<vType>` line: IDM car following, SL2015 sublane lane changing."""
    return (
        f'  <vType id="{t.id}" vClass="{"truck" if t.truck else "passenger"}" length="{t.length}" '
        f'width="{t.width}" maxSpeed="{t.max_speed}" accel="{t.accel}" decel="{t.decel}" '
        f'emergencyDecel="{t.decel + 3}" tau="{t.tau}" minGap="{t.min_gap}" carFollowModel="IDM" '
        f'laneChangeModel="SL2015" latAlignment="center" maxSpeedLat="{t.max_speed_lat}" '
        f'lcAccelLat="{t.accel_lat}" minGapLat="{t.min_gap_lat}" lcSigma="0.2" '
        f'lcSpeedGain="{t.lc_speed_gain}" '
        f'lcKeepRight="0.5"{_lc_attributes(t)} speedDev="0"/>'
    )


def _lc_attributes(t: VehicleType) -> str:
    """The optional SL2015 attributes of a vType (empty when unset, so default routes files are unchanged)."""
    out = ""
    if t.lc_cooperative is not None:
        out += f' lcCooperative="{t.lc_cooperative}"'
    if t.lc_assertive is not None:
        out += f' lcAssertive="{t.lc_assertive}"'
    return out
