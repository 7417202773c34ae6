"""Metrics of one predictor's predictions against the ground truth (the paper's Tables 1 and 2).

Definitions (documented in the README):
- Accuracy of a class: share of the samples whose TRUE intention is that class that were predicted as it
  (an answer that did not parse counts as wrong). Overall accuracy: share of all samples predicted right.
- Lateral / longitudinal error at time tau: predicted minus true y / x in the target frame (y across the
  road, +left; x along it) at the grid's evaluation times tau (samllm.timegrid: 1, 2, 3, 4 s after the
  prediction start on the default grid). RMSE per class over the
  samples of that TRUE class that have a trajectory; Table 1's Lat/Lon pool the four time points.
- Time per sample: mean wall time per prediction (batch time / batch size for batched predictors).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from samllm.errors import SamllmError
from samllm.timegrid import DEFAULT as DEFAULT_GRID
from samllm.vocab import INTENTION_NAMES

CLASSES = INTENTION_NAMES


@dataclass
class EvalSet:
    """One predictor's predictions aligned with the ground truth, as arrays.

    Attributes:
        name: predictor label (column header in the tables).
        true_intention: (n,) 0 keep, 1 left, 2 right.
        pred_intention: (n,) predicted class, -1 where the answer did not parse.
        pred_xy: (n, len(times), 2) predicted (x, y) at `times` (target frame, m); NaN where missing.
        true_xy: (n, len(times), 2) true (x, y) at `times`.
        latency_s: (n,) wall time per sample (s).
        tokens: (n,) generated tokens (0 for non-LLM predictors).
        parse_ok: (n,) whether the answer parsed.
        sam_params: (n, 4) W, D, v0, dvx where the prediction is SAM-parametric, else NaN.
        times: evaluation times (s after the prediction start; default: the default grid's, 1, 2, 3, 4 s).
        output_chars: (n,) characters of the final answer text (NaN for non-text predictors).
        output_numbers: (n,) numbers in the final answer.
        meta: describe() of the predictor.
        true_sam: (n, 4) the SAM fit of each sample's true path (W, D, v0, dvx; NaN for keep samples), where
            the dataset is known (prediction Parquets with --against).
        hist_xy: (n,) object array of each sample's (k, 2) history positions in the target frame (m), where
            the dataset is known.
    """

    name: str
    true_intention: np.ndarray
    pred_intention: np.ndarray
    pred_xy: np.ndarray
    true_xy: np.ndarray
    latency_s: np.ndarray
    tokens: np.ndarray
    parse_ok: np.ndarray
    sam_params: np.ndarray | None = None
    times: tuple[float, ...] = field(default_factory=lambda: tuple(DEFAULT_GRID.eval_times().tolist()))
    output_chars: np.ndarray | None = None
    output_numbers: np.ndarray | None = None
    sample_ids: list[str] | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    true_sam: np.ndarray | None = None
    hist_xy: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.true_intention)
        for name in ("pred_intention", "pred_xy", "true_xy", "latency_s", "tokens", "parse_ok"):
            if len(getattr(self, name)) != n:
                raise ValueError(
                    f"EvalSet {self.name}: {name} has {len(getattr(self, name))} rows, expected {n}"
                )


def _rmse(err: np.ndarray) -> float | None:
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err**2))) if len(err) else None


def wilson(k: int, n: int, z: float = 1.96) -> list[float] | None:
    """The 95 % Wilson score interval [low, high] of k successes in n trials (None for n = 0): it stays
    inside [0, 1] and is honest at 7/7 or 0/88, where the normal approximation is not."""
    if n <= 0:
        return None
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [float(max(0.0, centre - half)), float(min(1.0, centre + half))]


def evaluate(es: EvalSet) -> dict[str, Any]:
    """Table 1 and Table 2 figures, confusion matrix, speed and output size of one EvalSet (JSON-ready)."""
    ti, pi = np.asarray(es.true_intention), np.asarray(es.pred_intention)
    err = np.asarray(es.pred_xy, dtype=float) - np.asarray(es.true_xy, dtype=float)
    has_traj = np.isfinite(np.asarray(es.pred_xy, dtype=float)).all(axis=(1, 2))
    out: dict[str, Any] = {
        "predictor": es.name,
        "samples": int(len(ti)),
        "overall_accuracy": float(np.mean(pi == ti)) if len(ti) else None,
        "overall_accuracy_ci95": wilson(int(np.sum(pi == ti)), len(ti)),
        "parse_failures": int((~np.asarray(es.parse_ok, dtype=bool)).sum()),
        "without_trajectory": int((~has_traj).sum()),
        "classes": {},
        "times_s": list(es.times),
    }
    for c, cname in enumerate(CLASSES):
        sel = ti == c
        e = err[sel & has_traj]
        out["classes"][cname] = {
            "n": int(sel.sum()),
            "accuracy": float(np.mean(pi[sel] == c)) if sel.any() else None,
            "accuracy_ci95": wilson(int(np.sum(pi[sel] == c)), int(sel.sum())),
            "lat_rmse": _rmse(e[:, :, 1]),
            "lon_rmse": _rmse(e[:, :, 0]),
            "lat_rmse_at": [_rmse(e[:, k, 1]) for k in range(len(es.times))],
            "lon_rmse_at": [_rmse(e[:, k, 0]) for k in range(len(es.times))],
        }
    conf = np.zeros((3, 4), dtype=int)  # rows: true class; columns: predicted keep/left/right/unparsed
    for t_c in range(3):
        for p_c in range(3):
            conf[t_c, p_c] = int(((ti == t_c) & (pi == p_c)).sum())
        conf[t_c, 3] = int(((ti == t_c) & ((pi < 0) | (pi > 2))).sum())
    out["confusion"] = {
        "rows_true": list(CLASSES),
        "cols_pred": [*CLASSES, "unparsed"],
        "counts": conf.tolist(),
    }
    lat = np.asarray(es.latency_s, dtype=float)
    out["time_per_sample_ms"] = float(np.mean(lat) * 1000) if len(lat) else None
    tok = np.asarray(es.tokens, dtype=float)
    # None (n/a in the tables) for a predictor that generates no tokens (the baselines), not 0.0
    out["tokens_per_sample"] = float(np.mean(tok)) if len(tok) and tok.any() else None
    out["meta"] = dict(es.meta or {})
    if es.output_chars is not None:
        out["answer_chars_per_sample"] = (
            float(np.nanmean(es.output_chars)) if np.isfinite(es.output_chars).any() else None
        )
    if es.output_numbers is not None:
        out["answer_numbers_per_sample"] = (
            float(np.nanmean(es.output_numbers)) if np.isfinite(es.output_numbers).any() else None
        )
    # Lane-change-only lateral RMSE at the last time point: the headline figure of the paper's Table 2.
    lc = (ti > 0) & has_traj
    out["lc_lat_rmse_last"] = _rmse(err[lc][:, -1, 1]) if lc.any() else None
    out["keep_lat_rmse_last"] = out["classes"]["keep"]["lat_rmse_at"][-1]
    return out


def pool(sets: list[EvalSet]) -> list[EvalSet]:
    """Merge EvalSets of the same predictor (e.g. one replay file per recording) into one, keeping the order
    in which predictors first appear. "The same" means the same name, adapter (sha256) and answer format:
    replays of two adapters are never pooled under one name; their columns get the adapter's short hash.

    Raises:
        SamllmError: a sample id twice in one predictor's files (the same file given twice).
    """
    groups: dict[tuple, list[EvalSet]] = {}
    for s in sets:
        key = (s.name, (s.meta or {}).get("adapter_sha256"), (s.meta or {}).get("format"))
        groups.setdefault(key, []).append(s)
    names = [k[0] for k in groups]
    out = []
    for (name, sha, fmt), group in groups.items():
        if len({tuple(g.times) for g in group}) > 1:
            raise SamllmError(
                f"{name}: the files were evaluated at different times "
                f"({'; '.join(sorted({', '.join(f'{v:g}' for v in g.times) + ' s' for g in group}))}): "
                "samples cut on different time grids cannot be pooled"
            )
        if names.count(name) > 1:
            name = f"{name} ({(sha or 'no adapter').removeprefix('sha256:')[:8]}{', ' + fmt if fmt else ''})"
        ids = (
            None
            if any(g.sample_ids is None for g in group)
            else [i for g in group for i in g.sample_ids or []]
        )
        if ids is not None and len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise SamllmError(f"{name}: sample {dup!r} is predicted twice (the same file given twice?)")
        if len(group) == 1:
            out.append(group[0] if group[0].name == name else dataclasses.replace(group[0], name=name))
            continue

        def cat(attr: str, group: list[EvalSet] = group):
            vals = [getattr(g, attr) for g in group]
            if any(v is None for v in vals):
                return None
            return np.concatenate([np.asarray(v) for v in vals])

        out.append(
            EvalSet(
                name=name,
                true_intention=cat("true_intention"),
                pred_intention=cat("pred_intention"),
                pred_xy=cat("pred_xy"),
                true_xy=cat("true_xy"),
                latency_s=cat("latency_s"),
                tokens=cat("tokens"),
                parse_ok=cat("parse_ok"),
                sam_params=cat("sam_params"),
                times=group[0].times,
                output_chars=cat("output_chars"),
                output_numbers=cat("output_numbers"),
                sample_ids=ids,
                meta=group[0].meta,
                true_sam=cat("true_sam"),
                hist_xy=cat("hist_xy"),
            )
        )
    return out
