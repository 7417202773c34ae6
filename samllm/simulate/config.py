"""`SimConfig`: every setting of one simulated highway recording (road, demand, driver models, output)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from samllm.errors import SamllmError

KMH = 1.0 / 3.6


@dataclass(frozen=True)
class SimConfig:
    """Settings of one simulated recording; the defaults are the ones in the reference notes.

    Road: two straight one-way carriageways of `lanes` lanes each, `lane_width` m wide, separated by a
    `median` m wide median, `road_length` m long; the highD "visible" stretch is the `window` m in the
    middle. Demand: random (Poisson) arrivals of `flow` vehicles/h per direction, `truck_share` of them
    trucks. Time: `warmup` s of simulation before frame 1, then `minutes` of recording at `frame_rate` Hz
    (the SUMO step length is 1 / frame_rate).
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

    def __post_init__(self) -> None:
        checks = [
            (1 <= self.recording_id <= 99, "recording_id must be 1-99 (highD uses two-digit prefixes)"),
            (self.minutes > 0, "minutes must be positive"),
            (self.seed >= 0, "seed must be >= 0"),
            (self.lanes in (2, 3), "lanes must be 2 or 3 per direction"),
            (2.5 <= self.lane_width <= 5.0, "lane_width must be 2.5-5.0 m"),
            (self.median >= 0, "median must be >= 0 m"),
            (0 < self.flow <= 6000, "flow must be in (0, 6000] vehicles/h per direction"),
            (0 <= self.truck_share <= 1, "truck_share must be in [0, 1]"),
            (50 <= self.window <= self.road_length - 400, "window must be >= 50 m and leave 200 m of road each side"),
            (self.speed_limit > 0, "speed_limit must be positive"),
            (self.warmup >= 0, "warmup must be >= 0 s"),
            (self.frame_rate > 0, "frame_rate must be positive"),
            (self.car_types >= 1 and self.truck_types >= 1, "need at least one car and one truck type"),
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

    def as_dict(self) -> dict:
        return asdict(self)
