"""Kinematic baselines: constant velocity (`cv`) and constant acceleration (`ca`).

Both extrapolate the target's current state in the target frame. Their intention is a rule on the
lateral displacement they predict at the end of the horizon: beyond `lc_threshold_m` (default half a
3.5 m lane, 1.75 m) to the left = left lane change, to the right = right lane change, else keep lane.
"""

from __future__ import annotations

import time

import numpy as np

from samllm.predictors.base import Prediction, Predictor
from samllm.predictors.features import current_state
from samllm.prompts.formats import CA_MAX_ABS_ACCEL


def intention_from_lateral(y_end: float, threshold: float) -> int:
    """0 keep, 1 left (y_end >= threshold), 2 right (y_end <= -threshold)."""
    if y_end >= threshold:
        return 1
    if y_end <= -threshold:
        return 2
    return 0


class KinematicPredictor(Predictor):
    """x(t) = vx·t + ½·ax·t², y(t) = vy·t + ½·ay·t² (ax = ay = 0 for constant velocity)."""

    def __init__(
        self,
        name: str,
        use_acceleration: bool,
        lc_threshold_m: float = 1.75,
        max_abs_accel: float = CA_MAX_ABS_ACCEL,
    ):
        self.name = name
        self.use_acceleration = use_acceleration
        self.lc_threshold_m = lc_threshold_m
        # Measured accelerations are noisy; clipping keeps a single spike from throwing the 4 s
        # extrapolation off by tens of metres.
        self.max_abs_accel = max_abs_accel
        self.t = self.grid.traj_times()  # use_grid switches to the samples' grid

    def describe(self) -> dict:
        return {
            "predictor": self.name,
            "model": None,
            "adapter": None,
            "adapter_sha256": None,
            "format": None,
            "config": {
                "lc_threshold_m": self.lc_threshold_m,
                "max_abs_accel": self.max_abs_accel,
                "use_acceleration": self.use_acceleration,
            },
        }

    def predict(self, samples: list[dict]) -> list[Prediction]:
        t0 = time.perf_counter()
        state = np.array([current_state(r) for r in samples], float).reshape(-1, 4)
        vx, vy, ax, ay = state.T
        if self.use_acceleration:
            ax = np.clip(ax, -self.max_abs_accel, self.max_abs_accel)
            ay = np.clip(ay, -self.max_abs_accel, self.max_abs_accel)
        else:
            ax = ay = np.zeros_like(vx)
        t = self.t[None, :]
        x = vx[:, None] * t + 0.5 * ax[:, None] * t**2
        y = vy[:, None] * t + 0.5 * ay[:, None] * t**2
        # The answer points at the grid's evaluation times themselves (1.5 s lies between two 0.04 s steps
        # of the trajectory; the nearest step would put 1.48 s positions under 1.5 s).
        te = self.grid.eval_times()[None, :]
        pts = np.stack(
            [vx[:, None] * te + 0.5 * ax[:, None] * te**2, vy[:, None] * te + 0.5 * ay[:, None] * te**2], -1
        )
        per = (time.perf_counter() - t0) / max(1, len(samples))
        out = []
        for i, row in enumerate(samples):
            xy = np.column_stack([x[i], y[i]])
            out.append(
                Prediction(
                    sample_id=str(row.get("sample_id", i)),
                    intention=intention_from_lateral(float(y[i, -1]), self.lc_threshold_m),
                    probs=None,
                    representation="points",
                    sam_params=None,
                    points=pts[i],
                    traj_t=self.t.copy(),
                    traj_xy=xy,
                    latency_s=per,
                )
            )
        return out
