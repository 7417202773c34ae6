"""Trajectory resampling shared by replay and evaluation: predictions and ground truth at common times,
and the target frame <-> map frame transform.

Target frame: origin at the target at the prediction start, x along `yaw` (the road's direction of travel,
map frame), +y to the target's left. Times are seconds after the prediction start.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

#: The paper's evaluation times (s after the prediction start).
EVAL_TIMES = (1.0, 2.0, 3.0, 4.0)


def stack_at(preds: list, times: np.ndarray) -> np.ndarray:
    """(n, len(times), 2) positions of `Prediction`s (traj_t, traj_xy) at `times` (target frame), NaN where a predictor gave none."""
    out = np.full((len(preds), len(times), 2), np.nan)
    for i, p in enumerate(preds):
        if p.traj_xy is None or len(p.traj_t) == 0:
            continue
        xy = np.asarray(p.traj_xy, dtype=float)
        tt = np.asarray(p.traj_t, dtype=float)
        if len(tt) == len(times) and np.allclose(tt, times):
            out[i] = xy
        else:
            out[i, :, 0] = np.interp(times, tt, xy[:, 0], left=np.nan, right=np.nan)
            out[i, :, 1] = np.interp(times, tt, xy[:, 1], left=np.nan, right=np.nan)
    return out


def truth_at(truth: pa.Table, times: np.ndarray) -> np.ndarray:
    """(n, len(times), 2) true positions at `times` from a table with the full-rate ground truth columns gt_t, gt_x, gt_y (0 at t = 0)."""
    n = truth.num_rows
    out = np.full((n, len(times), 2), np.nan)
    gx = truth.column("gt_x")
    valid = gx.is_valid().to_numpy(zero_copy_only=False)
    if not valid.any():
        return out
    k = len(truth.column("gt_t").drop_null()[0])
    sel = np.flatnonzero(valid)
    take = pa.array(sel)
    gt_t = np.asarray(truth.column("gt_t").take(take).combine_chunks().flatten()).reshape(-1, k)
    gt_x = np.asarray(gx.take(take).combine_chunks().flatten()).reshape(-1, k)
    gt_y = np.asarray(truth.column("gt_y").take(take).combine_chunks().flatten()).reshape(-1, k)
    # The ground truth starts after t = 0, where the target sits at the origin by definition.
    tt = np.c_[np.zeros(len(sel)), gt_t]
    xx, yy = np.c_[np.zeros(len(sel)), gt_x], np.c_[np.zeros(len(sel)), gt_y]
    for j, tau in enumerate(times):
        idx = np.clip(np.argmax(tt >= tau - 1e-9, axis=1), 1, k)
        w = (tau - tt[np.arange(len(sel)), idx - 1]) / (tt[np.arange(len(sel)), idx] - tt[np.arange(len(sel)), idx - 1])
        w = np.clip(w, 0, 1)
        r = np.arange(len(sel))
        out[sel, j, 0] = xx[r, idx - 1] + w * (xx[r, idx] - xx[r, idx - 1])
        out[sel, j, 1] = yy[r, idx - 1] + w * (yy[r, idx] - yy[r, idx - 1])
    return out


def to_map(x: np.ndarray, y: np.ndarray, ox: np.ndarray, oy: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Target-frame points (n, k) of targets with origins (ox, oy) and axes at yaw (n,) into the map frame."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return ox[:, None] + c * x - s * y, oy[:, None] + s * x + c * y
