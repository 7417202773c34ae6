"""Results broken down by what the scene looked like at its time: |vy| band, lane position, road, offset
to the crossing. It shows where a predictor fails (a threshold on the lateral speed gets the scenes with
lateral motion and misses those without), which the overall figures hide.

Groupings (`BY`), from the dataset's samples table joined on sample_id:
- `vy`: |vy| at the scene time (m/s, target frame), bands `VY_BANDS`;
- `lane`: lane_position (rightmost, middle, leftmost, only; "unknown" when null);
- `road`: num_lanes ("3 lanes"; "unknown" when null);
- `offset`: lane-change samples by lc_offset_s (s from the scene time to the crossing), bands of 1 s;
  keep samples are "keep"; imported scenes, which do not give it, "unknown";
- `class`: the target's class (car, truck, ...).
Each group gives, per true class, the count and accuracy, the lane-change lateral RMSE at the last
evaluation time and the keep-lane longitudinal RMSE there (m).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa

from samllm.errors import SamllmError
from samllm.evaluate.metrics import CLASSES, EvalSet

#: |vy| bands (m/s): lower edges; the last band is open.
VY_BANDS = (0.0, 0.3, 0.6, 1.0)
#: lc_offset_s bands (s): lower edges; the last band is open.
OFFSET_BANDS = (0.0, 1.0, 2.0, 3.0, 4.0)
BY = ("vy", "lane", "road", "offset", "class")
#: The samples columns each grouping reads.
COLUMNS = {
    "vy": ["vy"],
    "lane": ["lane_position"],
    "road": ["num_lanes"],
    "offset": ["lc_offset_s", "intention"],
    "class": ["class"],
}


def _bands(values: np.ndarray, edges: tuple[float, ...], unit: str) -> np.ndarray:
    names = [f"{a:g}-{b:g} {unit}" for a, b in zip(edges, edges[1:], strict=False)] + [
        f">={edges[-1]:g} {unit}"
    ]
    out = np.full(len(values), "unknown", dtype=object)
    ok = np.isfinite(values)
    idx = np.clip(np.searchsorted(edges, values[ok], side="right") - 1, 0, len(edges) - 1)
    out[ok] = np.asarray(names, dtype=object)[idx]
    return out


def _column(samples: pa.Table, name: str) -> np.ndarray:
    if name not in samples.column_names:
        raise SamllmError(f"the samples table has no {name!r} column (needed by --by)")
    return np.asarray(samples.column(name).to_pylist(), dtype=object)


def labels(samples: pa.Table, by: str) -> np.ndarray:
    """The group label of each row of `samples` under grouping `by` (one of BY)."""
    if by not in BY:
        raise SamllmError(f"--by {by!r}: expected one of {', '.join(BY)}")
    if by == "vy":
        vy = np.array([np.nan if v is None else abs(float(v)) for v in _column(samples, "vy")])
        return _bands(vy, VY_BANDS, "m/s")
    if by == "offset":
        off = np.array([np.nan if v is None else float(v) for v in _column(samples, "lc_offset_s")])
        out = _bands(off, OFFSET_BANDS, "s")
        out[_column(samples, "intention") == 0] = "keep"
        return out
    if by == "road":
        return np.array(
            [f"{v} lanes" if v is not None else "unknown" for v in _column(samples, "num_lanes")], object
        )
    col = _column(samples, {"lane": "lane_position", "class": "class"}[by])
    return np.array([v if v is not None else "unknown" for v in col], dtype=object)


def _rmse(err: np.ndarray) -> float | None:
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err**2))) if len(err) else None


def breakdown(es: EvalSet, groups: np.ndarray) -> list[dict[str, Any]]:
    """Per group (in sorted order): n and accuracy per true class, overall accuracy, lane-change lateral
    RMSE and keep-lane longitudinal RMSE at the last evaluation time (m)."""
    ti, pi = np.asarray(es.true_intention), np.asarray(es.pred_intention)
    err = np.asarray(es.pred_xy, float)[:, -1, :] - np.asarray(es.true_xy, float)[:, -1, :]
    if len(groups) != len(ti):
        raise SamllmError(f"{es.name}: {len(groups)} group labels for {len(ti)} predictions")
    out = []
    for g in sorted(set(groups.tolist()), key=_order):
        sel = groups == g
        row: dict[str, Any] = {
            "group": g,
            "n": int(sel.sum()),
            "accuracy": float(np.mean(pi[sel] == ti[sel])),
        }
        for c, name in enumerate(CLASSES):
            m = sel & (ti == c)
            row[name] = {"n": int(m.sum()), "accuracy": float(np.mean(pi[m] == c)) if m.any() else None}
        row["lc_lat_rmse_last"] = _rmse(err[sel & (ti > 0), 1])
        row["keep_lon_rmse_last"] = _rmse(err[sel & (ti == 0), 0])
        out.append(row)
    return out


def _order(label: str) -> tuple:
    """Bands in numeric order, then names; 'unknown' last."""
    head = label.lstrip(">=").split("-")[0].split(" ")[0]
    try:
        return (0, float(head), label)
    except ValueError:
        return (2 if label == "unknown" else 1, 0.0, label)


def aligned_labels(es: EvalSet, samples: pa.Table, by: str) -> np.ndarray:
    """Group labels of `es`'s predictions (joined on sample_id with `samples`)."""
    if es.sample_ids is None:
        raise SamllmError(f"{es.name}: predictions without sample ids cannot be broken down")
    pos = {s: i for i, s in enumerate(samples.column("sample_id").to_pylist())}
    missing = [s for s in es.sample_ids if s not in pos]
    if missing:
        raise SamllmError(f"{es.name}: {len(missing)} prediction(s) not in the samples, e.g. {missing[0]!r}")
    return labels(samples, by)[[pos[s] for s in es.sample_ids]]


def markdown(by: str, rows_per_predictor: dict[str, list[dict[str, Any]]]) -> str:
    """One table for grouping `by`: a row per (group, predictor)."""
    from samllm.evaluate.report import _f

    head = (
        f"| {by} | predictor | n (keep/left/right) | keep acc | left acc | right acc | overall | "
        "LC lat RMSE at end (m) | keep lon RMSE at end (m) |"
    )
    lines = [head, "|---" * 9 + "|"]
    groups = sorted({r["group"] for rows in rows_per_predictor.values() for r in rows}, key=_order)
    for g in groups:
        for name, rows in rows_per_predictor.items():
            r = next((x for x in rows if x["group"] == g), None)
            if r is None:
                continue
            counts = "/".join(str(r[c]["n"]) for c in CLASSES)
            accs = [_f(r[c]["accuracy"], 2) for c in CLASSES]
            lines.append(
                f"| {g} | {name} | {counts} | "
                + " | ".join(accs)
                + f" | {_f(r['accuracy'], 3)} | {_f(r['lc_lat_rmse_last'], 2)}"
                + f" | {_f(r['keep_lon_rmse_last'], 2)} |"
            )
    return "\n".join(lines)
