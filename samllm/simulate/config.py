"""`SimConfig`: every setting of one simulated highway recording (road, demand, driver models, output)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from samllm.errors import SamllmError

KMH = 1.0 / 3.6
# Settings that existed before the variety settings: `as_dict` always records them. The later ones are
# recorded only when they differ from their default, so a default run still writes the same
# XX_simulation.json, byte for byte, as before they existed (an absent key means the default).
_ORIGINAL_FIELDS = (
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
)
MAX_TRUCK_SPEED = (
    27.0  # m/s: the trucks' vType maxSpeed (demand.py), so desired truck speeds above it are moot
)
BOTTLENECK_OFFSET = 100.0  # m: the slow stretch starts this far downstream of the window's end
BOTTLENECK_MIN_LENGTH = 200.0  # m: shorter slow stretches hold too few vehicles to back a queue up


@dataclass(frozen=True)
class SimConfig:
    """Settings of one simulated recording; the defaults are the ones in the reference notes.

    Road: two straight one-way carriageways of `lanes` lanes each, `lane_width` m wide, separated by a
    `median` m wide median, `road_length` m long; the highD "visible" stretch is the `window` m in the
    middle. Demand: random (Poisson) arrivals of `flow` vehicles/h per direction, `truck_share` of them
    trucks. Time: `warmup` s of simulation before frame 1, then `minutes` of recording at `frame_rate` Hz
    (the SUMO step length is 1 / frame_rate).

    Driver variety (ranges are (min, max), sampled uniformly per vehicle type; every default reproduces
    the settings of the reference notes exactly):
        speed_limit: edge speed (m/s); desired speeds are factors of it. speed_limit_signed False writes
            speedLimit -1 into recordingMeta (highD's "no limit"), the edge speed then only scales them.
        car_max_speed_lat, truck_max_speed_lat: SL2015 `maxSpeedLat` (m/s), the lateral speed of a lane
            change (peak lateral speed; duration ~ lane width / it).
        car_accel_lat, truck_accel_lat: SL2015 `lcAccelLat` (m/s^2), how fast the lateral speed may
            change: small values make a lane change start slowly (the lateral speed takes seconds to
            build up, as in real traffic, where the driver's decision precedes most of the motion).
        car_tau, truck_tau: IDM desired time headway (s); smaller = closer following.
        car_speed_mean, car_speed_sd, car_speed_clip: cars' desired speed factor on the limit, drawn per
            vehicle from N(mean, sd) clipped to the range.
        truck_speed: trucks' desired speed (m/s), uniform per vehicle (capped by their maxSpeed 27 m/s).
        lc_cooperative: SL2015 `lcCooperative` range (0-1; None = SUMO's default 1.0, not written).
        lc_assertive: SL2015 `lcAssertive` range (> 0, required gaps are divided by it; None = 1.0).
        car_lc_speed_gain, truck_lc_speed_gain: SL2015 `lcSpeedGain` ranges (eagerness to change lanes
            for speed; None = 0.5 for every type, the reference setting).
        position_noise: standard deviation (m) of the tracking noise added to the written x and y
            (0 = none); noise_corr_s: its correlation time (s), see `samllm.simulate.noise`.
        bottleneck_speed: speed limit (m/s) of the road from `BOTTLENECK_OFFSET` m after the window to the
            end (0 = none): above its capacity a queue forms and backs up into the window (congestion).
        right_speed_lat_factor, right_accel_lat_factor: while a vehicle moves to the right (its lateral
            speed toward the right above `sumo_run.RIGHT_ONSET` m/s), its maxSpeedLat and lcAccelLat are
            its type's times these factors (set through TraCI, restored when the motion stops; 1 = off,
            the type's values in both directions). SL2015 has one lateral speed per type for both
            directions, but real right changes start later and then move faster than left ones (real
            dev scenes: vy 0.14 m/s at the scene time, 2.77 m across the next 4 s).
    """

    recording_id: int = 1
    minutes: float = 15.0
    seed: int = 0
    lanes: int = 3
    lane_width: float = 3.75
    median: float = 3.0
    flow: float = 2400.0
    truck_share: float = 0.2
    window: float = 420.0
    road_length: float = 3000.0
    speed_limit: float = 130.0 * KMH
    warmup: float = 300.0
    frame_rate: float = 25.0
    car_types: int = 20
    truck_types: int = 20
    speed_limit_signed: bool = True
    car_max_speed_lat: tuple[float, float] = (0.7, 1.2)
    truck_max_speed_lat: tuple[float, float] = (0.7, 1.1)
    car_accel_lat: tuple[float, float] = (0.6, 1.2)
    truck_accel_lat: tuple[float, float] = (0.5, 1.0)
    car_tau: tuple[float, float] = (0.9, 1.5)
    truck_tau: tuple[float, float] = (1.3, 2.0)
    car_speed_mean: float = 0.9
    car_speed_sd: float = 0.1
    car_speed_clip: tuple[float, float] = (0.65, 1.2)
    truck_speed: tuple[float, float] = (22.0, 25.5)
    lc_cooperative: tuple[float, float] | None = None
    lc_assertive: tuple[float, float] | None = None
    car_lc_speed_gain: tuple[float, float] | None = None
    truck_lc_speed_gain: tuple[float, float] | None = None
    position_noise: float = 0.0
    noise_corr_s: float = 0.5
    bottleneck_speed: float = 0.0
    right_speed_lat_factor: float = 1.0
    right_accel_lat_factor: float = 1.0

    def __post_init__(self) -> None:
        # Over 60 lines on purpose: a flat table of one check per field, read top to bottom like the field
        # list; split into pieces it would only scatter the ranges.
        # Ranges may arrive as lists (from JSON or click); store tuples so the config stays hashable.
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, list):
                object.__setattr__(self, f.name, tuple(float(x) for x in v))
        checks = [
            (1 <= self.recording_id <= 99, "recording_id must be 1-99 (highD uses two-digit prefixes)"),
            (self.minutes > 0, "minutes must be positive"),
            (self.seed >= 0, "seed must be >= 0"),
            (self.lanes in (2, 3, 4), "lanes must be 2, 3 or 4 per direction"),
            (2.5 <= self.lane_width <= 5.0, "lane_width must be 2.5-5.0 m"),
            (self.median >= 0, "median must be >= 0 m"),
            (0 < self.flow <= 6000, "flow must be in (0, 6000] vehicles/h per direction"),
            (0 <= self.truck_share <= 1, "truck_share must be in [0, 1]"),
            (
                50 <= self.window <= self.road_length - 400,
                "window must be >= 50 m and leave 200 m of road each side",
            ),
            (self.speed_limit > 0, "speed_limit must be positive"),
            (self.warmup >= 0, "warmup must be >= 0 s"),
            (self.frame_rate > 0, "frame_rate must be positive"),
            (self.car_types >= 1 and self.truck_types >= 1, "need at least one car and one truck type"),
            (
                _range_ok(self.car_max_speed_lat, 0.05, 5.0),
                "car_max_speed_lat must be a range (min <= max) within 0.05-5 m/s",
            ),
            (
                _range_ok(self.truck_max_speed_lat, 0.05, 5.0),
                "truck_max_speed_lat must be a range (min <= max) within 0.05-5 m/s",
            ),
            (
                _range_ok(self.car_accel_lat, 0.05, 5.0),
                "car_accel_lat must be a range (min <= max) within 0.05-5 m/s^2",
            ),
            (
                _range_ok(self.truck_accel_lat, 0.05, 5.0),
                "truck_accel_lat must be a range (min <= max) within 0.05-5 m/s^2",
            ),
            (_range_ok(self.car_tau, 0.1, 5.0), "car_tau must be a range (min <= max) within 0.1-5 s"),
            (_range_ok(self.truck_tau, 0.1, 5.0), "truck_tau must be a range (min <= max) within 0.1-5 s"),
            (0 < self.car_speed_mean <= 3, "car_speed_mean must be in (0, 3] (a factor on the speed limit)"),
            (0 <= self.car_speed_sd <= 1, "car_speed_sd must be in [0, 1]"),
            (
                _range_ok(self.car_speed_clip, 0.05, 3.0),
                "car_speed_clip must be a range (min <= max) within 0.05-3",
            ),
            (
                _range_ok(self.truck_speed, 1.0, MAX_TRUCK_SPEED),
                f"truck_speed must be a range (min <= max) within 1-{MAX_TRUCK_SPEED:g} m/s",
            ),
            (
                self.lc_cooperative is None or _range_ok(self.lc_cooperative, 0.0, 1.0),
                "lc_cooperative must be a range (min <= max) within 0-1",
            ),
            (
                self.lc_assertive is None or _range_ok(self.lc_assertive, 0.01, 10.0),
                "lc_assertive must be a range (min <= max) within 0.01-10",
            ),
            (
                self.car_lc_speed_gain is None or _range_ok(self.car_lc_speed_gain, 0.0, 20.0),
                "car_lc_speed_gain must be a range (min <= max) within 0-20",
            ),
            (
                self.truck_lc_speed_gain is None or _range_ok(self.truck_lc_speed_gain, 0.0, 20.0),
                "truck_lc_speed_gain must be a range (min <= max) within 0-20",
            ),
            (0 <= self.position_noise <= 1, "position_noise must be 0-1 m"),
            (0 < self.noise_corr_s <= 10, "noise_corr_s must be in (0, 10] s"),
            (
                self.bottleneck_speed == 0 or 1 <= self.bottleneck_speed < self.speed_limit,
                "bottleneck_speed must be 0 (none) or 1 m/s up to below speed_limit",
            ),
            (
                self.bottleneck_speed == 0
                or self.road_length - (self.window_start + self.window + BOTTLENECK_OFFSET)
                >= BOTTLENECK_MIN_LENGTH,
                f"bottleneck_speed needs at least {BOTTLENECK_OFFSET + BOTTLENECK_MIN_LENGTH:g} m of road "
                "after the window",
            ),
            (0.2 <= self.right_speed_lat_factor <= 5, "right_speed_lat_factor must be 0.2-5"),
            (0.2 <= self.right_accel_lat_factor <= 10, "right_accel_lat_factor must be 0.2-10"),
        ]
        for ok, message in checks:
            if not ok:
                raise SamllmError(f"simulate: {message}")

    @property
    def step_length(self) -> float:
        """SUMO step length (s): one recorded frame per step."""
        return 1.0 / self.frame_rate

    @property
    def num_frames(self) -> int:
        """Frames in the recording (frame 1 .. num_frames)."""
        return int(round(self.minutes * 60.0 * self.frame_rate))

    @property
    def window_start(self) -> float:
        """x (m, SUMO frame) where the visible window starts; it ends at window_start + window."""
        return (self.road_length - self.window) / 2.0

    @property
    def right_boost(self) -> bool:
        """True when right lane changes get their own lateral speed or acceleration (`sumo_run`)."""
        return self.right_speed_lat_factor != 1.0 or self.right_accel_lat_factor != 1.0

    @property
    def bottleneck_start(self) -> float | None:
        """x (m, SUMO frame, along the eastbound edge) where the slow stretch begins; None without one."""
        return self.window_start + self.window + BOTTLENECK_OFFSET if self.bottleneck_speed > 0 else None

    def as_dict(self) -> dict:
        """The settings as a JSON-ready dict: every original setting, and each later one only where it
        differs from its default (see `_ORIGINAL_FIELDS`), ranges as lists."""
        values = asdict(self)
        defaults = {f.name: f.default for f in fields(self)}
        return {
            k: (list(v) if isinstance(v, tuple) else v)
            for k, v in values.items()
            if k in _ORIGINAL_FIELDS or v != defaults[k]
        }


def _range_ok(r: object, lo: float, hi: float) -> bool:
    """`r` is a (min, max) pair of finite numbers with lo <= min <= max <= hi."""
    if not isinstance(r, tuple) or len(r) != 2:
        return False
    try:
        a, b = float(r[0]), float(r[1])
    except (TypeError, ValueError):
        return False
    return math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi
