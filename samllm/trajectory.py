"""Trajectory resampling shared by replay and evaluation: predictions and ground truth at common times,
and the target frame <-> map frame transform.

Target frame: origin at the target at the prediction start, x along `yaw` (the road's direction of travel,
map frame), +y to the target's left. Times are seconds after the prediction start.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa


def lerp_at(src_t: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Linear interpolation of `values` (n, k, ...) sampled at the common times `src_t` (k,) at `times`;
    NaN outside [src_t[0], src_t[-1]]. One index computation for all rows."""
    src_t = np.asarray(src_t, dtype=float)
    times = np.asarray(times, dtype=float)
    hi = np.clip(np.searchsorted(src_t, times - 1e-9), 1, len(src_t) - 1)
    lo = hi - 1
    span = src_t[hi] - src_t[lo]
    w = np.where(span > 0, (times - src_t[lo]) / np.where(span > 0, span, 1), 0.0)
    w = w.reshape((1, -1) + (1,) * (values.ndim - 2))
    out = values[:, lo] * (1 - w) + values[:, hi] * w
    outside = (times < src_t[0] - 1e-9) | (times > src_t[-1] + 1e-9)
    out[:, outside] = np.nan
    return out


def stack_at(preds: list, times: np.ndarray) -> np.ndarray:
    """(n, len(times), 2) positions of `Prediction`s (traj_t, traj_xy) at `times` (target frame, m); NaN
    where a predictor gave none. Vectorised when all predictions share their time grid (the usual case)."""
    times = np.asarray(times, dtype=float)
    out = np.full((len(preds), len(times), 2), np.nan)
    if not preds:
        return out
    ref = np.asarray(preds[0].traj_t, dtype=float)
    same = np.array(
        [
            p.traj_xy is not None
            and len(p.traj_t) == len(ref)
            and (p.traj_t is preds[0].traj_t or np.array_equal(p.traj_t, ref))
            for p in preds
        ]
    )
    if same.any() and len(ref) > 1:
        full = np.stack([np.asarray(preds[i].traj_xy, dtype=float) for i in np.flatnonzero(same)])
        out[same] = lerp_at(ref, full, times)
    for i in np.flatnonzero(~same):
        p = preds[i]
        if p.traj_xy is None or len(p.traj_t) == 0:
            continue
        xy = np.asarray(p.traj_xy, dtype=float)
        tt = np.asarray(p.traj_t, dtype=float)
        out[i, :, 0] = np.interp(times, tt, xy[:, 0], left=np.nan, right=np.nan)
        out[i, :, 1] = np.interp(times, tt, xy[:, 1], left=np.nan, right=np.nan)
    return out


def truth_at(truth: pa.Table, times: np.ndarray) -> np.ndarray:
    """(n, len(times), 2) true positions at `times` from a table with the full-rate ground truth columns
    gt_t, gt_x, gt_y (lists; null where the future is unknown). The target is at the origin at t = 0."""
    n = truth.num_rows
    out = np.full((n, len(times), 2), np.nan)
    gx = truth.column("gt_x")
    valid = gx.is_valid().to_numpy(zero_copy_only=False)
    if not valid.any():
        return out
    sel = np.flatnonzero(valid)
    take = pa.array(sel)
    flat_t = np.asarray(truth.column("gt_t").take(take).combine_chunks().flatten())
    k = len(flat_t) // len(sel)
    gt_t = flat_t.reshape(-1, k)
    gt_x = np.asarray(gx.take(take).combine_chunks().flatten()).reshape(-1, k)
    gt_y = np.asarray(truth.column("gt_y").take(take).combine_chunks().flatten()).reshape(-1, k)
    xy = np.stack([np.c_[np.zeros(len(sel)), gt_x], np.c_[np.zeros(len(sel)), gt_y]], axis=-1)
    if np.array_equal(gt_t, np.broadcast_to(gt_t[0], gt_t.shape)):
        out[sel] = lerp_at(np.r_[0.0, gt_t[0]], xy, times)
        return out
    for j, i in enumerate(sel):  # rows on different time grids (not produced by samllm itself)
        tt = np.r_[0.0, gt_t[j]]
        out[i, :, 0] = np.interp(times, tt, xy[j, :, 0], left=np.nan, right=np.nan)
        out[i, :, 1] = np.interp(times, tt, xy[j, :, 1], left=np.nan, right=np.nan)
    return out


def to_map(
    x: np.ndarray, y: np.ndarray, ox: np.ndarray, oy: np.ndarray, yaw: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Target-frame points (n, k) of targets with origins (ox, oy) and axes at yaw (n,) into the map frame."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return ox[:, None] + c * x - s * y, oy[:, None] + s * x + c * y
