"""`SampleConfig`: windows, sampling mix and fitting choices of prediction samples.

The defaults are LC-LLM's and SAM-LLM's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from samllm import sam
from samllm.errors import SamllmError
from samllm.timegrid import DEFAULT as DEFAULT_GRID
from samllm.timegrid import TimeGrid

#: At most this many lane-change offsets per event (each one is a sample per event: bounded work).
MAX_OFFSETS = 200
#: Spacing (s) of `--lc-offsets horizon`: every 0.2 s, LC-LLM's 20-point step.
HORIZON_STEP_S = 0.2


def parse_offsets(text: str, horizon_s: float = DEFAULT_GRID.horizon_s) -> tuple[float, ...]:
    """Lane-change offsets (s before the crossing) from their text form:

    - "0,0.5,1": those times;
    - "0:4:0.25": start:stop:step, the stop excluded (0, 0.25, ..., 3.75);
    - "horizon" or "horizon:STEP": every STEP s (default 0.2) from 0 to below `horizon_s`, i.e. every time
      whose crossing lies within the prediction horizon after it (LC-LLM's scenes are such times).

    Raises:
        SamllmError: malformed text, a non-positive step, or more than MAX_OFFSETS offsets.
    """
    t = text.strip()
    try:
        if t.startswith("horizon"):
            rest = t[len("horizon") :]
            step = float(rest[1:]) if rest.startswith(":") else HORIZON_STEP_S
            if rest and not rest.startswith(":"):
                raise ValueError(t)
            start, stop = 0.0, float(horizon_s)
        elif ":" in t:
            parts = [float(v) for v in t.split(":")]
            if len(parts) != 3:
                raise ValueError(t)
            start, stop, step = parts
        else:
            return tuple(float(v) for v in t.split(",") if v.strip())
    except ValueError:
        raise SamllmError(
            f"lane-change offsets: expected seconds like 0,0.5,1, a range start:stop:step like 0:4:0.25, or "
            f"horizon[:step], got {text[:60]!r}"
        ) from None
    if not (np.isfinite([start, stop, step]).all() and step > 0):
        raise SamllmError(f"lane-change offsets {text[:60]!r}: the step must be a positive number of seconds")
    n = int(np.ceil((stop - start) / step - 1e-9)) if stop > start else 0
    if n > MAX_OFFSETS:
        raise SamllmError(f"lane-change offsets {text[:60]!r}: {n} offsets, at most {MAX_OFFSETS}")
    # rounded to the microsecond so that 0.2 * 3 is 0.6 (the offsets name the samples' phases)
    return tuple(round(start + k * step, 6) for k in range(n))


@dataclass(frozen=True)
class SampleConfig:
    """How samples are cut from a recording.

    Attributes:
        history_s: T_input, history length before the reference time (s).
        history_step_s: spacing of history points (s); history_s / history_step_s + 1 points, the last at 0.
        gap_s: t_h, gap between the last observation (reference time) and the prediction start (s).
        horizon_s: T_p, prediction length (s).
        answer_points: number of points of the 4-point answers (evenly spaced over T_p after the gap).
        answer_points_20: number of points of the 20-point answers.
        neighbour_range_m: neighbours further than this along x are ignored (m).
        mix: keep : left : right proportions (the paper's test set by default). All lane-change events
            are used; the number of keep samples is n_lane_changes * keep / (left + right).
        keep_margin_s: keep-lane windows must also be this far (s) from any lane-change crossing of the
            vehicle, so a vehicle already drifting towards a crossing just after the horizon is not "keep".
        num_keep: exact number of keep samples per recording (overrides `mix`).
        seed: seed of the keep-lane sampling (combined with the recording id).
        sam_model: SAM variant fitted to lane changes (see samllm.sam.MODELS).
        drop_overlapping: drop lane-change events with another lane change of the same vehicle inside
            their window (double lane changes make the SAM fit meaningless).
        lc_offsets: times (s) before the boundary crossing at which each lane change is sampled (0 = at
            the crossing, the paper's protocol). Real scenes (LC-LLM's) are taken earlier in the
            manoeuvre, often before any lateral motion shows: a lane-change sample is any time whose
            crossing lies within the horizon after it, which `parse_offsets("horizon")` (0, 0.2, ...,
            3.8 s) covers. The SAM target of each sample is fitted from its own reference time.
    """

    # The time grid's fields (samllm.timegrid.TimeGrid: its defaults, its checks in __post_init__, `grid`).
    history_s: float = DEFAULT_GRID.history_s
    history_step_s: float = DEFAULT_GRID.history_step_s
    gap_s: float = DEFAULT_GRID.gap_s
    horizon_s: float = DEFAULT_GRID.horizon_s
    answer_points: int = 4
    answer_points_20: int = 20
    neighbour_range_m: float = 200.0
    mix: tuple[int, int, int] = (1836, 428, 502)
    keep_margin_s: float = 3.0
    num_keep: int | None = None
    seed: int = 0
    sam_model: str = sam.DEFAULT_MODEL
    drop_overlapping: bool = True
    lc_offsets: tuple[float, ...] = (0.0,)

    def __post_init__(self) -> None:
        try:
            TimeGrid(self.history_s, self.history_step_s, self.gap_s, self.horizon_s)
        except SamllmError as exc:
            raise SamllmError(str(exc).replace("time grid:", "sample config:")) from None
        if len(self.mix) != 3 or min(self.mix) < 0 or self.mix[1] + self.mix[2] <= 0:
            raise SamllmError(
                f"sample config: mix must be three non-negative numbers keep:left:right, got {self.mix}"
            )
        sam.get_model(self.sam_model)
        offs = tuple(float(v) for v in self.lc_offsets)
        object.__setattr__(self, "lc_offsets", offs)
        if len(offs) > MAX_OFFSETS:
            raise SamllmError(f"sample config: {len(offs)} lc_offsets, at most {MAX_OFFSETS}")
        if not offs or len(set(offs)) != len(offs) or not all(0 <= v < self.horizon_s for v in offs):
            raise SamllmError(
                f"sample config: lc_offsets must be distinct times in [0, horizon_s) s, got {self.lc_offsets}"
            )

    @property
    def grid(self) -> TimeGrid:
        """The sample times (history, gap, horizon) as one TimeGrid."""
        return TimeGrid(self.history_s, self.history_step_s, self.gap_s, self.horizon_s)

    def history_times(self) -> np.ndarray:
        """Offsets (s) of the history points from the reference time: -T_input .. 0."""
        return self.grid.history_times()

    def answer_times(self, n_points: int) -> np.ndarray:
        """Offsets (s) of n answer points after the reference time: gap + T_p·k/n, k = 1..n."""
        return self.grid.answer_times(n_points)

    def gt_times(self, frame_rate: float) -> np.ndarray:
        """Offsets (s) of the full-rate ground truth: gap + k / frame_rate, k = 1 .. T_p·frame_rate."""
        return self.grid.gt_times(frame_rate)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["mix"] = list(self.mix)
        d["lc_offsets"] = list(self.lc_offsets)
        return d
