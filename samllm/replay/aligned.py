"""A replay's predictions aligned with the ground truth at the evaluation times (target frame)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from samllm.predictors.base import Prediction
from samllm.trajectory import stack_at, truth_at
from samllm.vocab import SAM_PARAMS


@dataclass(frozen=True)
class Aligned:
    """Row i is query i: what was predicted, what happened, and whether it can be scored.

    Attributes:
        eval_t: (k,) evaluation times after the prediction start (s).
        pred_eval: (n, k, 2) predicted (x, y) at eval_t, target frame (m); NaN where the answer gave none.
        true_eval: (n, k, 2) true (x, y) at eval_t (m); NaN where the recording ends before.
        intent_pred: (n,) predicted intention (0 keep, 1 left, 2 right), -1 when the answer did not parse.
        intent_true: (n,) true intention, -1 where the future is not known.
        evaluated: (n,) the truth is known at every eval_t and the true intention too.
        sam: (n, 4) SAM parameters W (m), D (s), v0 (m/s), dvx (m/s); NaN where the answer is not SAM.
    """

    eval_t: np.ndarray
    pred_eval: np.ndarray
    true_eval: np.ndarray
    intent_pred: np.ndarray
    intent_true: np.ndarray
    evaluated: np.ndarray
    sam: np.ndarray

    @property
    def lat_err(self) -> np.ndarray:
        """(n, k) lateral error pred - true (target-frame y, m); NaN where either is unknown."""
        return self.pred_eval[..., 1] - self.true_eval[..., 1]

    @property
    def lon_err(self) -> np.ndarray:
        """(n, k) longitudinal error pred - true (target-frame x, m)."""
        return self.pred_eval[..., 0] - self.true_eval[..., 0]

    @property
    def correct(self) -> np.ndarray:
        """(n,) evaluated and the predicted intention is the true one (an unparsed answer never is)."""
        return self.evaluated & (self.intent_pred == self.intent_true)


def align(truth: pa.Table, preds: list[Prediction], times: np.ndarray) -> Aligned:
    """Predictions and truth (sample_id, intention, gt_t, gt_x, gt_y rows, in query order) at `times` (s)."""
    times = np.asarray(times, dtype=float)
    pred_eval = stack_at(preds, times)
    true_eval = truth_at(truth, times)
    intent_true = truth.column("intention").fill_null(-1).to_numpy().astype(np.int64)
    intent_pred = np.array([-1 if p.intention is None else int(p.intention) for p in preds], dtype=np.int64)
    sam = np.array(
        [[p.sam_params[k] for k in SAM_PARAMS] if p.sam_params else [np.nan] * 4 for p in preds],
        dtype=float,
    ).reshape(-1, 4)
    return Aligned(
        eval_t=times,
        pred_eval=pred_eval,
        true_eval=true_eval,
        intent_pred=intent_pred,
        intent_true=intent_true,
        evaluated=np.isfinite(true_eval).all(axis=(1, 2)) & (intent_true >= 0),
        sam=sam,
    )
