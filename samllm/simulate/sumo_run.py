"""Run one SUMO simulation with libsumo and collect the raw states of vehicles near the visible window."""

from __future__ import annotations

import contextlib
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from samllm.errors import SamllmError
from samllm.extras import install_hint
from samllm.simulate.config import SimConfig
from samllm.simulate.demand import VehicleType
from samllm.simulate.network import EDGE_WEST

# Vehicles whose front is within this distance (m) of the window are kept: enough for the longest truck
# plus the smoothing margin on both sides of the visible span.
COLLECT_MARGIN = 40.0
# m/s toward the right: a lateral speed above it starts a right change's own lateral dynamics
# (`SimConfig.right_speed_lat_factor`); SL2015's in-lane wander (lcSigma 0.2) stays below it.
RIGHT_ONSET = 0.1
# m/s: the right change's dynamics end (the type's values come back) once the lateral speed toward the
# right falls below this.
RIGHT_END = 0.02


@dataclass
class RawStates:
    """Per-step vehicle states from SUMO, one entry per (frame, vehicle) near the window.

    Attributes:
        frame: recording frame (1 = first step after the warm-up).
        vehicle: index into `vehicle_ids`.
        x, y: front-bumper centre, SUMO frame (m, y up).
        angle: SUMO heading (degrees, 0 = north, clockwise).
        speed: speed along the heading (m/s); accel: its rate (m/s^2).
        vehicle_ids: SUMO ids in order of first appearance.
        collisions: number of collisions SUMO reported during the recording.
        right_moves_boosted: right moves given their own lateral dynamics (in-lane moves and the warm-up
            included; 0 when off).
    """

    frame: np.ndarray
    vehicle: np.ndarray
    x: np.ndarray
    y: np.ndarray
    angle: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    vehicle_ids: list[str]
    collisions: int
    right_moves_boosted: int = 0


def _import_libsumo():
    try:
        # libsumo prints a pyarrow version warning on import; it does not use pyarrow for what we call.
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            import libsumo
    except ImportError:
        raise SamllmError(
            "SUMO is not installed (eclipse-sumo, libsumo, sumolib): " + install_hint("sim")
        ) from None
    return libsumo


class _RightChanges:
    """Per-direction lateral dynamics: a vehicle moving right gets its type's maxSpeedLat and
    lcAccelLat times `cfg.right_*_factor` until the motion stops (TraCI per-vehicle settings).

    SUMO's lateral speed is positive to the driver's left, on either carriageway. Deterministic: it
    reacts only to SUMO's (seeded) states, in the order SUMO reports them.
    """

    def __init__(self, libsumo, cfg: SimConfig, types: dict[str, VehicleType]):
        self.vehicle = libsumo.vehicle
        self.types = types
        self.speed = cfg.right_speed_lat_factor
        self.accel = cfg.right_accel_lat_factor
        self.active: set[str] = set()
        self.started = 0

    def update(self, vid: str, speed_lat: float) -> None:
        """Switch `vid`'s right-change dynamics on or off from its lateral speed (m/s, + left)."""
        if vid in self.active:
            if -speed_lat < RIGHT_END:
                self._set(vid, 1.0, 1.0)
                self.active.discard(vid)
        elif -speed_lat > RIGHT_ONSET and vid in self.types:
            self._set(vid, self.speed, self.accel)
            self.active.add(vid)
            self.started += 1

    def forget(self, vid: str) -> None:
        """`vid` left the simulation."""
        self.active.discard(vid)

    def _set(self, vid: str, speed: float, accel: float) -> None:
        t = self.types[vid]
        self.vehicle.setMaxSpeedLat(vid, t.max_speed_lat * speed)
        self.vehicle.setParameter(vid, "laneChangeModel.lcAccelLat", f"{t.accel_lat * accel:.4f}")


def run(cfg: SimConfig, net: Path, routes: Path, workdir: Path, types: dict[str, VehicleType]) -> RawStates:
    """Simulate warm-up plus recording and return the states of vehicles near the window.

    SUMO runs single-threaded with `--seed cfg.seed`, the sublane model at 0.5 m resolution and one step
    per frame, so the same config gives the same states. `types` is the routes' vehicle id -> vType; with
    `cfg.right_boost` each right move gets its own lateral dynamics from it (`_RightChanges`).
    """
    libsumo = _import_libsumo()
    tc = libsumo.constants
    right = _RightChanges(libsumo, cfg, types) if cfg.right_boost else None
    variables: tuple[int, ...] = (tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_ACCELERATION)
    if right is not None:
        variables += (tc.VAR_SPEED_LAT,)
    lo = cfg.window_start - COLLECT_MARGIN
    hi = cfg.window_start + cfg.window + COLLECT_MARGIN
    warmup_steps = int(round(cfg.warmup / cfg.step_length))
    index: dict[str, int] = {}
    cols: dict[str, list] = {k: [] for k in ("frame", "vehicle", "x", "y", "angle", "speed", "accel")}
    collisions = 0
    old = os.getcwd()
    try:
        os.chdir(workdir)  # SUMO writes nothing else, but keep relative paths inside the work folder
        libsumo.start(_sumo_args(cfg, net, routes, workdir))
        for step in range(warmup_steps + cfg.num_frames):
            libsumo.simulationStep()
            for vid in libsumo.simulation.getDepartedIDList():
                libsumo.vehicle.subscribe(vid, variables)
            states = libsumo.vehicle.getAllSubscriptionResults()
            if right is not None:
                for vid in libsumo.simulation.getArrivedIDList():
                    right.forget(vid)
                for vid, res in states.items():
                    right.update(vid, res[tc.VAR_SPEED_LAT])
            if step < warmup_steps:
                continue
            frame = step - warmup_steps + 1
            collisions += libsumo.simulation.getCollidingVehiclesNumber()
            for vid, res in states.items():
                x, y = res[tc.VAR_POSITION]
                if not lo <= x <= hi:
                    continue
                k = index.get(vid)
                if k is None:
                    k = index[vid] = len(index)
                for name, value in zip(
                    cols,
                    (frame, k, x, y, res[tc.VAR_ANGLE], res[tc.VAR_SPEED], res[tc.VAR_ACCELERATION]),
                    strict=True,
                ):
                    cols[name].append(value)
    except libsumo.TraCIException as exc:
        raise SamllmError(f"SUMO failed: {exc}") from None
    finally:
        with contextlib.suppress(Exception):
            libsumo.close()
        os.chdir(old)
    return RawStates(
        frame=np.asarray(cols["frame"], dtype=np.int32),
        vehicle=np.asarray(cols["vehicle"], dtype=np.int64),
        x=np.asarray(cols["x"]),
        y=np.asarray(cols["y"]),
        angle=np.asarray(cols["angle"]),
        speed=np.asarray(cols["speed"]),
        accel=np.asarray(cols["accel"]),
        vehicle_ids=list(index),
        collisions=int(collisions),
        right_moves_boosted=right.started if right is not None else 0,
    )


def _sumo_args(cfg: SimConfig, net: Path, routes: Path, workdir: Path) -> list[str]:
    """SUMO's command line: one step per frame, sublane model at 0.5 m, seeded, one thread, warnings off."""
    return [
        "sumo",
        "-n",
        str(net),
        "-r",
        str(routes),
        "--step-length",
        f"{cfg.step_length:.6f}",
        "--lateral-resolution",
        "0.5",
        "--seed",
        str(cfg.seed),
        "--no-step-log",
        "true",
        "--no-warnings",
        "true",
        "--collision.action",
        "warn",
        "--collision.check-junctions",
        "false",
        "--threads",
        "1",
        "--error-log",
        str(workdir / "sumo-errors.txt"),
    ]


def is_westbound(vehicle_id: str) -> bool:
    """True for vehicles on edge W (highD drivingDirection 1); ids are prefixed with their edge."""
    return vehicle_id.startswith(EDGE_WEST)


def sumo_version() -> str:
    """SUMO's version string, e.g. 'SUMO 1.28.0'."""
    return str(_import_libsumo().getVersion()[1])
