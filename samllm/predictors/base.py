"""The predictor interface: `Prediction` (one per sample) and the `Predictor` base class.

Every trajectory is in the target frame: origin at the target at the prediction start, x forward
(direction of travel), +y to the target's left, metres; times in seconds after the prediction start.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any

import numpy as np

from samllm.timegrid import DEFAULT as DEFAULT_GRID
from samllm.timegrid import TimeGrid, check_same
from samllm.vocab import INTENTION_NAMES

INTENTIONS = INTENTION_NAMES


@dataclasses.dataclass
class Prediction:
    """A predictor's answer for one sample.

    Attributes:
        sample_id: the sample's id.
        intention: 0 keep lane, 1 left lane change, 2 right lane change; None when no answer parsed.
        probs: class probabilities (keep, left, right), or None.
        representation: "points" (answer points, interpolated) or "sam" (SAM parameters, continuous).
        sam_params: {"W", "D", "v0", "dvx"} (m, s, m/s, m/s) when representation is "sam".
        points: (k, 2) answer points (x, y) in m at the format's answer times, when given.
        traj_t: (n,) s after the prediction start: the predictor's grid's `traj_times()` (0 .. gap +
            horizon every 0.04 s; 0 .. 4 s on the default grid).
        traj_xy: (n, 2) m, target frame.
        thought: the chain-of-thought text; raw_text: the full generated text (LLM only).
        tokens: generated tokens (0 for non-LLM predictors); latency_s: wall time per sample (s).
        parse_ok / parse_reason: whether the answer parsed, and why not.
    """

    sample_id: str
    intention: int | None
    probs: list[float] | None
    representation: str
    sam_params: dict | None
    points: np.ndarray | None
    traj_t: np.ndarray
    traj_xy: np.ndarray
    thought: str | None = None
    raw_text: str | None = None
    tokens: int = 0
    latency_s: float = 0.0
    parse_ok: bool = True
    parse_reason: str | None = None
    attempts: int = 1

    def __repr__(self) -> str:
        """One line: id, intention, representation, parameters or end point, tokens, parse status (the
        dataclass's repr printed the whole 101-point trajectory)."""
        from samllm.vocab import LABELS

        label = LABELS.get(self.intention, "?") if self.intention is not None else "none"
        if self.sam_params:
            shape = ", ".join(f"{k}={v:.3g}" for k, v in self.sam_params.items())
        elif len(self.traj_xy):
            end = np.asarray(self.traj_xy)[-1]
            shape = f"end ({end[0]:.1f}, {end[1]:.2f}) m at {float(np.asarray(self.traj_t)[-1]):g} s"
        else:
            shape = "no trajectory"
        status = "" if self.parse_ok else f", unparsed: {self.parse_reason}"
        return (
            f"Prediction({self.sample_id!r}, {self.intention} {label}, {self.representation}: {shape}, "
            f"{self.tokens} tokens{status})"
        )


class Predictor(abc.ABC):
    """Base class: `name`, `describe()` and `predict(samples)`; samples are rows of the samples table.

    `grid` is the time grid of the samples being predicted (trajectory and answer times follow it);
    `trained_grid` is the one a learned model's answers are for (None: the predictor adapts to any grid,
    as the kinematic ones do). `use_grid` switches to the samples' grid and refuses one other than the
    trained grid, so an answer is never decoded at times it was not written for.
    """

    name: str = "base"
    grid: TimeGrid = DEFAULT_GRID
    trained_grid: TimeGrid | None = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        # Every predictor's own `predict` takes rows (dicts); wrapping it here, once, lets callers pass a
        # pyarrow Table / RecordBatch or a pandas DataFrame of sample rows too, without each predictor
        # converting (an Arrow column has no `.get`, which is what a Table used to fail on).
        super().__init_subclass__(**kwargs)
        own = cls.__dict__.get("predict")
        if own is not None and not getattr(own, "_accepts_tables", False):
            cls.predict = _accepting_tables(own)  # type: ignore[method-assign]

    def use_grid(self, grid: TimeGrid) -> None:
        """Predict samples cut on `grid`.

        Raises:
            SamllmError: the predictor was trained on another grid.
        """
        if self.trained_grid is not None:
            check_same(self.trained_grid, grid, f"predictor {self.name}")
        self.grid = grid
        self.t = grid.traj_times()

    @abc.abstractmethod
    def predict(self, samples: list[dict]) -> list[Prediction]:
        """One Prediction per sample, in order.

        Args:
            samples: rows of the samples table: a list of dicts, a pyarrow Table or RecordBatch, or a
                pandas DataFrame (converted to dicts first; see `as_rows`).
        """

    def describe(self) -> dict[str, Any]:
        """What produced the predictions: predictor name, model id, adapter path/sha256, format, config."""
        return {
            "predictor": self.name,
            "model": None,
            "adapter": None,
            "adapter_sha256": None,
            "format": None,
            "config": {},
        }


def as_rows(samples: Any) -> list[dict]:
    """Sample rows as a list of dicts, from a list/tuple of dicts, a pyarrow Table or RecordBatch, or a
    pandas DataFrame (pandas is not imported unless a DataFrame is given).

    Raises:
        SamllmError: anything else (the type is named).
    """
    import pyarrow as pa

    from samllm.errors import SamllmError

    if isinstance(samples, list):
        return samples
    if isinstance(samples, tuple):
        return list(samples)
    if isinstance(samples, pa.Table | pa.RecordBatch):
        return samples.to_pylist()
    if type(samples).__name__ == "DataFrame" and hasattr(samples, "to_dict"):
        # Through Arrow, so list columns (history_x, ...) and nulls come out as a Table's would.
        return pa.Table.from_pandas(samples, preserve_index=False).to_pylist()
    raise SamllmError(
        f"samples must be a list of dicts, a pyarrow Table or a pandas DataFrame, not "
        f"{type(samples).__name__}"
    )


def _accepting_tables(predict):
    """`predict` with its samples passed through `as_rows` first."""
    import functools

    @functools.wraps(predict)
    def wrapper(self, samples, *args, **kwargs):
        return predict(self, as_rows(samples), *args, **kwargs)

    wrapper._accepts_tables = True
    return wrapper
