"""Resampling helpers: vectorised paths agree with per-row np.interp; map-frame transform."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from samllm.predictors.base import Prediction
from samllm.timegrid import DEFAULT as DEFAULT_GRID
from samllm.trajectory import stack_at, to_map, truth_at


def pred(t, xy):
    return Prediction("s", 0, None, "points", None, None, t, xy)


def test_stack_at_shared_and_odd_grids():
    t = DEFAULT_GRID.traj_times()
    a = pred(t, np.column_stack([30 * t, 0.5 * t**2]))
    odd_t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    b = pred(odd_t, np.column_stack([odd_t * 10, -odd_t]))
    none = Prediction("n", None, None, "points", None, None, np.zeros(0), None)
    got = stack_at([a, b, none, a], np.array([0.5, 1.0, 4.0, 4.5]))
    assert got[0, :3, 0] == pytest.approx([15.0, 30.0, 120.0])
    assert got[0, 1, 1] == pytest.approx(
        0.5, abs=1e-3
    )  # linear between 0.96 s and 1.0 s frames -> exact at 1.0
    assert got[1, :3, 0] == pytest.approx([5.0, 10.0, 40.0]) and got[1, 2, 1] == pytest.approx(-4.0)
    assert np.isnan(got[:, 3]).all() and np.isnan(got[2]).all()
    assert np.array_equal(got[0], got[3], equal_nan=True)


def test_truth_at_interpolates_from_the_origin():
    gt_t = np.arange(1, 101) / 25
    rows = {
        "gt_t": [gt_t.tolist(), None, gt_t.tolist()],
        "gt_x": [(gt_t * 20).tolist(), None, (gt_t * 10).tolist()],
        "gt_y": [(gt_t * 0.1).tolist(), None, np.zeros(100).tolist()],
    }
    got = truth_at(pa.table(rows), np.array([0.02, 1.0, 4.0]))
    assert got[0, :, 0] == pytest.approx([0.4, 20.0, 80.0])  # 0.02 s lies between the origin and frame 1
    assert np.isnan(got[1]).all() and got[2, 2, 0] == pytest.approx(40.0)


def test_to_map_rotates_and_shifts():
    x, y = to_map(
        np.array([[10.0]]), np.array([[1.0]]), np.array([100.0]), np.array([-5.0]), np.array([np.pi])
    )
    assert (x[0, 0], y[0, 0]) == pytest.approx((90.0, -6.0))  # driving towards -x, the left is -y
