"""`TimeGrid`: the times of a sample (history points, gap, horizon, answer and evaluation times), in one
place.

A sample's reference time is t = 0 (the last observation). History points lie at -history_s .. 0 every
history_step_s; the prediction covers gap_s .. gap_s + horizon_s; an n-point answer gives the target's
position at gap_s + horizon_s * k / n (k = 1..n); evaluation uses the 4-point answer times (1, 2, 3, 4 s by
default, the paper's). The grid is owned by the sample config, recorded in a dataset's stats.json, in an
adapter's card and in a replay's metadata, and used by rendering, parsing, trajectory rebuilding and
evaluation, so an answer is always decoded at the times it was written for.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from samllm.errors import SamllmError

#: Spacing (s) of a predictor's continuous trajectory (`Prediction.traj_t`): 25 Hz.
TRAJ_STEP_S = 0.04
#: Number of answer points whose times are the evaluation times.
EVAL_POINTS = 4


@dataclass(frozen=True)
class TimeGrid:
    """Sample times, all in seconds relative to the reference time (the last observation).

    Attributes:
        history_s: T_input, history length before the reference time.
        history_step_s: spacing of history points; history_s / history_step_s + 1 points, the last at 0.
        gap_s: t_h, gap between the reference time and the prediction start.
        horizon_s: T_p, prediction length.
    """

    history_s: float = 2.0
    history_step_s: float = 0.4
    gap_s: float = 0.0
    horizon_s: float = 4.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
                raise SamllmError(f"time grid: {f.name} must be a finite number, got {v!r}")
            object.__setattr__(self, f.name, float(v))
        for name in ("history_s", "history_step_s", "horizon_s"):
            if not getattr(self, name) > 0:
                raise SamllmError(f"time grid: {name} must be positive, got {getattr(self, name)}")
        if self.gap_s < 0:
            raise SamllmError(f"time grid: gap_s must be >= 0, got {self.gap_s}")
        ratio = self.history_s / self.history_step_s
        if abs(ratio - round(ratio)) > 1e-6:
            raise SamllmError("time grid: history_s must be a multiple of history_step_s")

    @property
    def end_s(self) -> float:
        """The last predicted time, gap_s + horizon_s."""
        return self.gap_s + self.horizon_s

    def history_times(self) -> np.ndarray:
        """Offsets of the history points from the reference time: -history_s .. 0."""
        n = int(round(self.history_s / self.history_step_s))
        return np.round(np.arange(-n, 1) * self.history_step_s, 9)

    def answer_times(self, n_points: int) -> np.ndarray:
        """Times of n answer points: gap + horizon * k / n, k = 1..n."""
        return np.round(self.gap_s + self.horizon_s * np.arange(1, n_points + 1) / n_points, 9)

    def eval_times(self) -> np.ndarray:
        """Times at which predictions are evaluated: the 4-point answer times (1, 2, 3, 4 s by default)."""
        return self.answer_times(EVAL_POINTS)

    def eval_keys(self) -> tuple[str, ...]:
        """The evaluation times as they name metric keys (`running_lat_rmse_<key>`): "1s" .. "4s" by
        default, "1p5s" .. "6s" with a 6 s horizon (see time_key)."""
        return tuple(time_key(t) for t in self.eval_times())

    def gt_times(self, frame_rate: float) -> np.ndarray:
        """Times of the full-rate ground truth: gap + k / frame_rate, k = 1 .. horizon * frame_rate."""
        n = int(round(self.horizon_s * frame_rate))
        return np.round(self.gap_s + np.arange(1, n + 1) / frame_rate, 9)

    def traj_times(self, step: float = TRAJ_STEP_S) -> np.ndarray:
        """0, step, ..., gap + horizon: the times of a predictor's continuous trajectory (rounded, so answer
        times compare exactly)."""
        return np.round(np.arange(0.0, self.end_s + step / 2, step), 6)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None, where: str = "") -> TimeGrid:
        """The grid of a dict holding its fields (a sample config, a card's `time_grid`); missing fields take
        the defaults (files written before the grid was recorded used them), other keys are ignored."""
        if d is None:
            return cls()
        if not isinstance(d, dict):
            raise SamllmError(f"{where + ': ' if where else ''}time grid must be an object, got {d!r}")
        try:
            return cls(**{f.name: d[f.name] for f in fields(cls) if f.name in d})
        except SamllmError as exc:
            raise SamllmError(f"{where + ': ' if where else ''}{exc}") from None

    def describe(self) -> str:
        return (
            f"history {self.history_s:g} s every {self.history_step_s:g} s, gap {self.gap_s:g} s, "
            f"horizon {self.horizon_s:g} s"
        )


DEFAULT = TimeGrid()


def time_key(t: float) -> str:
    """A time (s) as it names a key: "4s", "1p5s", "0p04s" (shortest form, to the microsecond). "p" stands
    for the decimal point because a "." in a field name would split a Foxglove message path
    (`/samllm/metrics.running_lat_rmse_1p5s`)."""
    return f"{float(t):.6f}".rstrip("0").rstrip(".").replace(".", "p") + "s"


def check_same(expected: TimeGrid, got: TimeGrid, what: str) -> None:
    """Refuse samples cut on another grid than the one a model was trained (or an answer written) for.

    Raises:
        SamllmError: naming both grids.
    """
    if expected != got:
        raise SamllmError(
            f"{what}: the samples were cut with {got.describe()}, but the model was trained with "
            f"{expected.describe()}; cut the samples with the model's grid (samllm dataset --history, "
            "--gap, --horizon; replay uses the adapter's grid) or use a model trained on this grid"
        )
