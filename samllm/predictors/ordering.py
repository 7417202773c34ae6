"""Predicting a long run of samples in predictor calls, in the order the predictor batches best.

The LLM predictor sorts a run's prompts by token length (`LLMPredictor.batch_order`), so each call, and
each batch inside it, holds prompts of similar length and pays for little left padding; the predictions
come back in the input order. Predictors without `batch_order` (or returning None) keep the input order.
"""

from __future__ import annotations

from collections.abc import Callable

from samllm.errors import SamllmError
from samllm.predictors.base import Prediction


def predict_in_order(
    predictor, rows: list[dict], chunk: int, progress: Callable[[int, int], None] | None = None
) -> list[Prediction]:
    """`predictor.predict` over `rows`, `chunk` rows per call, in `predictor.batch_order(rows)` order; the
    result is in the order of `rows`. `progress(0, total)` is called once the work is listed (so a progress
    line shows the total, and its clock starts, before the first call, which can take minutes for an LLM),
    then `progress(n_done, total)` after each call."""
    order = getattr(predictor, "batch_order", None)
    idx = order(rows) if order is not None else None
    idx = list(range(len(rows))) if idx is None else [int(i) for i in idx]
    if sorted(idx) != list(range(len(rows))):
        raise SamllmError(f"predictor {predictor.name}: batch_order is not a permutation of the samples")
    out: list[Prediction | None] = [None] * len(rows)
    if progress is not None:
        progress(0, len(rows))
    for start in range(0, len(idx), max(1, chunk)):
        sel = idx[start : start + max(1, chunk)]
        got = predictor.predict([rows[i] for i in sel])
        if len(got) != len(sel):
            raise SamllmError(
                f"predictor {predictor.name} returned {len(got)} predictions for {len(sel)} samples"
            )
        for i, g in zip(sel, got, strict=True):
            out[i] = g
        if progress is not None:
            progress(len(sel), len(rows))
    return out  # type: ignore[return-value]
