"""Training targets from samples-table rows (answer points, SAM parameters) and point interpolation."""

from __future__ import annotations

import numpy as np

from samllm.errors import SamllmError
from samllm.vocab import SAM_PARAMS

SAM_KEYS = SAM_PARAMS


def answer_points(rows: list[dict], n: int = 4) -> np.ndarray:
    """(len(rows), n, 2) ground-truth answer points (target frame, m) from columns ans<n>_x / ans<n>_y."""
    cx, cy = f"ans{n}_x", f"ans{n}_y"
    out = np.empty((len(rows), n, 2))
    for i, r in enumerate(rows):
        if r.get(cx) is None:
            raise SamllmError(
                f"sample {r.get('sample_id')}: ground truth {cx} missing (a with_future=False row?)"
            )
        out[i, :, 0], out[i, :, 1] = r[cx], r[cy]
    return out


def sam_params(rows: list[dict], model: str) -> np.ndarray:
    """(len(rows), 4) fitted SAM parameters (W, D, v0, dvx) of lane-change rows; NaN for keep rows.

    Uses the table's sam_* columns; rows without them are fitted here from gt_t/gt_x/gt_y with samllm.sam.
    """
    from samllm import sam

    out = np.full((len(rows), 4), np.nan)
    missing = []
    for i, r in enumerate(rows):
        if int(r["intention"]) == 0:
            continue
        vals = [r.get(f"sam_{k}") for k in SAM_KEYS]
        if all(v is not None and np.isfinite(v) for v in vals):
            out[i] = vals
        else:
            missing.append(i)
    if missing:
        t = np.asarray(rows[missing[0]]["gt_t"], float)
        y = np.array([rows[i]["gt_y"] for i in missing], float)
        x = np.array([rows[i]["gt_x"] for i in missing], float)
        vx0 = np.array([rows[i]["vx"] for i in missing], float)
        res = sam.fit(model, t, y, x, vx0)
        out[missing] = res.params
    return out


def interpolate_points(points: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(len(t), 2) trajectory through (0, 0) and 4 answer points at 1..4 s, as the LLM's point answers
    are rebuilt (samllm.prompts.trajectory_at)."""
    from samllm.prompts import ParsedAnswer, answer_times, trajectory_at

    k = len(points)
    parsed = ParsedAnswer(ok=True, points=np.asarray(points, float), point_times=answer_times(k))
    return trajectory_at(parsed, t, 0.0)
