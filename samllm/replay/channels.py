"""The replay's output messages: predictions, their scene, the reasoning log and running metrics.

Messages are grouped per time stamp (all predictions made at one instant in one message per channel), so a
stream replay of a whole recording costs one message per stamp, not one per vehicle. The channels are
declared in `samllm.store.channels`; a prediction item's fields are unified.json's `samllm.Predictions`
message (`samllm.store.channel_schemas.message_fields`), and its JSON text is built from that list.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from samllm import foxglove
from samllm.json_rows import json_values, template
from samllm.replay.aligned import Aligned
from samllm.store.channel_schemas import message_fields
from samllm.store.channels import PREDICTION
from samllm.timegrid import time_key
from samllm.vocab import INTENTION_NAMES, SAM_PARAMS

INTENTION_LABELS = INTENTION_NAMES
# Predicted path colours by intention (keep white-grey, left red, right blue), unparsed magenta.
PATH_COLOURS = (
    '{"r":0.9,"g":0.9,"b":0.9,"a":1}',
    '{"r":0.95,"g":0.2,"b":0.2,"a":1}',
    '{"r":0.2,"g":0.5,"b":1.0,"a":1}',
    '{"r":1.0,"g":0.0,"b":1.0,"a":1}',
)
TRUTH_COLOUR = '{"r":0.2,"g":0.9,"b":0.3,"a":0.9}'


def point_texts(x: np.ndarray, y: np.ndarray, z: float) -> list[str]:
    """Per row of (n, k) x/y arrays, the JSON text of its k foxglove Point3s (vectorised formatting)."""
    n, k = x.shape
    pts = template(
        '{"x":{{x}},"y":{{y}},"z":' + repr(z) + "}",
        x=json_values(pa.array(x.ravel()), 2),
        y=json_values(pa.array(y.ravel()), 2),
    ).to_pylist()
    return [",".join(pts[i * k : (i + 1) * k]) for i in range(n)]


def array_texts(a: np.ndarray, decimals: int | None = 3) -> pa.Array:
    """JSON array text per row of an (n, k) float array; NaN becomes null. Vectorised in Arrow."""
    n, k = a.shape
    flat = np.ascontiguousarray(a, dtype=float).ravel()
    vals = json_values(pa.array(flat, mask=~np.isfinite(flat)), decimals)
    lists = pa.ListArray.from_arrays(pa.array(np.arange(n + 1, dtype=np.int32) * k), vals)
    return pc.binary_join_element_wise("[", pc.binary_join(lists, ","), "]", "")


def _ragged_texts(rows: list[np.ndarray | None], decimals: int) -> pa.Array:
    """JSON array text per row of 1-D float arrays of any length; a None row is JSON null."""
    counts = np.array([0 if r is None else len(r) for r in rows], dtype=np.int32)
    flat = np.concatenate([r for r in rows if r is not None] or [np.zeros(0)])
    lists = pa.ListArray.from_arrays(
        pa.array(np.r_[0, np.cumsum(counts)].astype(np.int32)), _floats(flat, decimals)
    )
    return _opt(
        np.array([r is not None for r in rows]),
        pc.binary_join_element_wise("[", pc.binary_join(lists, ","), "]", ""),
    )


def _opt(valid: np.ndarray, text: pa.Array) -> pa.Array:
    """`text` where valid, JSON null elsewhere."""
    return pc.if_else(pa.array(valid), text, "null")


def _const(value: Any) -> pa.Scalar:
    return pa.scalar(json.dumps(value, default=str))


def _strings(values: Sequence[str | None]) -> pa.Array:
    return json_values(pa.array(values, pa.string()))


def _floats(v: np.ndarray, decimals: int | None = None) -> pa.Array:
    v = np.asarray(v, dtype=float)
    return json_values(pa.array(v, mask=~np.isfinite(v)), decimals)


def _ints(v: np.ndarray, null_below: int | None = None) -> pa.Array:
    v = np.asarray(v, dtype=np.int64)
    mask = None if null_below is None else v < null_below
    return json_values(pa.array(v, mask=mask))


@dataclass(frozen=True)
class Paths:
    """Map-frame paths every PATH_STEP_S of a replay's queries, and their target frames.

    Attributes:
        t: (m,) times after the prediction start (s).
        px, py: (n, m) predicted path, map frame (m); NaN where the answer gave none.
        tx, ty: (n, m) true path (m); NaN where the recording ends before.
        ox, oy, yaw: (n,) target-frame origin (map frame, m) and x-axis direction (rad).
    """

    t: np.ndarray
    px: np.ndarray
    py: np.ndarray
    tx: np.ndarray
    ty: np.ndarray
    ox: np.ndarray
    oy: np.ndarray
    yaw: np.ndarray


def _answer_columns(preds: list, al: Aligned) -> dict[str, pa.Array | pa.Scalar]:
    """The fields a prediction shares with the predictions table (its trajectory aside), as JSON text."""
    n = len(preds)
    probs = np.array([p.probs if p.probs else [np.nan] * 3 for p in preds], dtype=float).reshape(n, 3)
    points = [None if p.points is None else np.asarray(p.points, dtype=float).reshape(-1, 2) for p in preds]
    return {
        "intention": _ints(al.intent_pred, null_below=0),
        "probs": _opt(np.isfinite(probs).all(axis=1), array_texts(probs, 5)),
        "representation": _strings([p.representation for p in preds]),
        **{f"sam_{k}": _floats(al.sam[:, j], 4) for j, k in enumerate(SAM_PARAMS)},
        "points_x": _ragged_texts([None if r is None else r[:, 0] for r in points], 3),
        "points_y": _ragged_texts([None if r is None else r[:, 1] for r in points], 3),
        "thought": _strings([p.thought for p in preds]),
        "raw_text": _strings([p.raw_text for p in preds]),
        "tokens": _ints(np.array([p.tokens for p in preds])),
        # seconds, like the predictions table (replays before schema v4 wrote latency_ms)
        "latency_s": _floats(np.array([p.latency_s for p in preds]), 7),
        "parse_ok": pa.array(["true" if p.parse_ok else "false" for p in preds]),
        "parse_reason": _strings([p.parse_reason for p in preds]),
        "attempts": _ints(np.array([getattr(p, "attempts", 1) for p in preds])),
    }


def _truth_columns(paths: Paths, al: Aligned) -> dict[str, pa.Array | pa.Scalar]:
    """The paths, the true intention and the errors at the evaluation times, as JSON text."""
    t_text = pa.scalar("[" + ",".join(json.dumps(float(v)) for v in paths.t) + "]")
    e_text = pa.scalar("[" + ",".join(json.dumps(float(v)) for v in al.eval_t) + "]")
    path_tpl = '{"t":{{t}},"x":{{x}},"y":{{y}}}'
    has_path = np.isfinite(paths.px).all(axis=1) & np.isfinite(paths.py).all(axis=1)
    has_truth = np.isfinite(paths.tx).all(axis=1) & np.isfinite(paths.ty).all(axis=1)
    return {
        "trajectory": _opt(
            has_path, template(path_tpl, t=t_text, x=array_texts(paths.px), y=array_texts(paths.py))
        ),
        "ground_truth": _opt(
            has_truth, template(path_tpl, t=t_text, x=array_texts(paths.tx), y=array_texts(paths.ty))
        ),
        "true_intention": _ints(al.intent_true, null_below=0),
        "eval": _opt(
            al.evaluated,
            template(
                '{"t":{{t}},"pred_x":{{px}},"pred_y":{{py}},"true_x":{{tx}},"true_y":{{ty}},'
                '"lat_err":{{le}},"lon_err":{{oe}}}',
                t=e_text,
                px=array_texts(al.pred_eval[..., 0], 4),
                py=array_texts(al.pred_eval[..., 1], 4),
                tx=array_texts(al.true_eval[..., 0], 4),
                ty=array_texts(al.true_eval[..., 1], 4),
                le=array_texts(al.lat_err, 4),
                oe=array_texts(al.lon_err, 4),
            ),
        ),
    }


def prediction_texts(
    recording_id: str,
    sample_ids: pa.ChunkedArray,
    agent: np.ndarray,
    t0: np.ndarray,
    preds: list,
    desc: dict[str, Any],
    paths: Paths,
    al: Aligned,
) -> list[str]:
    """The JSON text of each prediction item of unified.json's `samllm.Predictions`, built column-wise in
    Arrow (one json.dumps per prediction made a stream replay of a whole recording several times slower).

    Raises:
        RuntimeError: the columns built here are not exactly the message's fields (a schema edit without
            its writer, or the reverse).
    """
    if not preds:
        return []
    intent = al.intent_pred
    cols: dict[str, pa.Array | pa.Scalar] = {
        "sample_id": json_values(sample_ids),
        "predictor": _const(desc.get("predictor")),
        **_answer_columns(preds, al),
        "recording_id": pa.scalar(json.dumps(recording_id)),
        "agent_id": _ints(agent),
        "t0": _floats(t0),
        "model": _const(desc.get("model")),
        "adapter_sha256": _const(desc.get("adapter_sha256")),
        "format": _const(desc.get("format")),
        "intention_label": _strings([INTENTION_LABELS[i] if i >= 0 else None for i in intent.tolist()]),
        "target_frame": template(
            '{"origin_x":{{ox}},"origin_y":{{oy}},"yaw":{{yaw}}}',
            ox=_floats(paths.ox),
            oy=_floats(paths.oy),
            yaw=_floats(paths.yaw),
        ),
        **_truth_columns(paths, al),
    }
    names = [f["name"] for f in message_fields(PREDICTION.schema_name)]
    if sorted(names) != sorted(cols):
        raise RuntimeError(
            f"internal: /samllm/prediction fields {sorted(set(names) ^ set(cols))} are in only one of "
            "schemas/unified.json and the writer"
        )
    body = ",".join(f'"{name}":{{{{{name}}}}}' for name in names)
    return template("{" + body + "}", **cols).to_pylist()


def scene_texts(
    ns: np.ndarray, agent: np.ndarray, lifetime_ns: int, paths: Paths, intent: np.ndarray, preds: list
) -> list[str]:
    """One SceneEntity text per prediction: the predicted path coloured by intention (none when the answer
    gave no path), the true path where known, and a label over the vehicle."""
    if not preds:
        return []
    has_path = np.isfinite(paths.px).all(axis=1)
    has_truth = np.isfinite(paths.tx).all(axis=1)
    colour = pc.take(pa.array(PATH_COLOURS), pa.array(np.where(intent >= 0, intent, 3)))
    path_pts = point_texts(np.nan_to_num(paths.px), np.nan_to_num(paths.py), 0.3)
    truth_pts = point_texts(np.nan_to_num(paths.tx), np.nan_to_num(paths.ty), 0.2)
    path = pc.if_else(pa.array(has_path), foxglove.line_texts(pa.array(path_pts), colour, 0.35), "")
    truth = pc.if_else(pa.array(has_truth), foxglove.line_texts(pa.array(truth_pts), TRUTH_COLOUR, 0.18), "")
    sep = pc.if_else(pa.array(has_path & has_truth), ",", "")
    labels = [
        f"{int(a)}: {INTENTION_LABELS[i] if i >= 0 else 'unparsed'}"
        + (f" {max(p.probs):.2f}" if p.probs else "")
        for a, i, p in zip(agent.tolist(), intent.tolist(), preds, strict=True)
    ]
    ids = pc.binary_join_element_wise('"prediction/', pa.array(agent).cast(pa.string()), '"', "")
    return foxglove.entity_texts(
        foxglove.time_json_column(ns),
        ids,
        lifetime=foxglove.time_json(lifetime_ns),
        lines=pc.binary_join_element_wise(path, sep, truth, ""),
        texts=foxglove.label_texts(
            _floats(paths.ox, 2), _floats(paths.oy, 2), "4.2", _strings(labels), colour, 13
        ),
    ).to_pylist()


def log_messages(ns: np.ndarray, agent: np.ndarray, preds: list) -> list[dict[str, Any] | None]:
    """foxglove.Log (level INFO) message per prediction that has a chain of thought, else None."""
    out: list[dict[str, Any] | None] = []
    for t, a, p in zip(ns.tolist(), agent.tolist(), preds, strict=True):
        if p.thought:
            stamp = json.loads(foxglove.time_json(t))
            out.append(
                {
                    "timestamp": stamp,
                    "level": 2,
                    "message": p.thought,
                    "name": f"samllm/agent/{a}",
                    "file": "",
                    "line": 0,
                }
            )
        else:
            out.append(None)
    return out


def running_metrics(
    stamp_of: np.ndarray,
    n_stamps: int,
    evaluated: np.ndarray,
    correct: np.ndarray,
    lat_err: np.ndarray,
    lon_err: np.ndarray,
    parse_fail: np.ndarray,
    eval_t: np.ndarray,
) -> list[dict[str, Any]]:
    """Per stamp: counts, this stamp's mean absolute errors at the last evaluation time, and running
    accuracy/RMSE so far. Keys name the evaluation times themselves (samllm.timegrid.time_key): on the
    default grid `running_lat_rmse_1s` .. `_4s`, `running_lon_rmse_4s`, `mean_abs_lat_err_4s`; with a 6 s
    horizon `running_lat_rmse_1p5s` .. `_6s` and `running_lon_rmse_6s`.

    Args:
        stamp_of: (n,) stamp index of each prediction (sorted ascending).
        evaluated: (n,) prediction has a known future; correct: (n,) intention right (evaluated only).
        lat_err, lon_err: (n, k) errors at the evaluation times (NaN where unknown).
        parse_fail: (n,) the answer did not parse.
        eval_t: (k,) the evaluation times (s after the prediction start) of the error columns.
    """
    keys = [time_key(t) for t in eval_t]
    k = lat_err.shape[1]
    if len(keys) != k:
        raise ValueError(f"running_metrics: {k} error columns but {len(keys)} evaluation times")
    last = keys[-1]
    lat2 = np.where(evaluated[:, None], np.nan_to_num(lat_err) ** 2, 0.0)
    has = evaluated[:, None] & np.isfinite(lat_err)
    lon2 = np.where(evaluated[:, None], np.nan_to_num(lon_err) ** 2, 0.0)

    def per_stamp(v):
        out = np.zeros((n_stamps,) + v.shape[1:])
        np.add.at(out, stamp_of, v)
        return out

    cnt = per_stamp(np.ones(len(stamp_of)))
    ev = per_stamp(evaluated.astype(float))
    cor = per_stamp((correct & evaluated).astype(float))
    pf = per_stamp(parse_fail.astype(float))
    s_lat, s_lon, s_has = per_stamp(lat2), per_stamp(lon2), per_stamp(has.astype(float))
    abs_lat4 = per_stamp(np.where(has[:, -1], np.abs(np.nan_to_num(lat_err[:, -1])), 0.0))
    abs_lon4 = per_stamp(np.where(has[:, -1], np.abs(np.nan_to_num(lon_err[:, -1])), 0.0))
    c_ev, c_cor, c_pf = np.cumsum(ev), np.cumsum(cor), np.cumsum(pf)
    c_lat, c_lon, c_has = np.cumsum(s_lat, axis=0), np.cumsum(s_lon, axis=0), np.cumsum(s_has, axis=0)
    out = []
    for i in range(n_stamps):

        def rmse(s, n):
            return float(np.sqrt(s / n)) if n > 0 else None

        m = {
            "predictions": int(cnt[i]),
            "evaluated": int(ev[i]),
            f"mean_abs_lat_err_{last}": float(abs_lat4[i] / s_has[i, -1]) if s_has[i, -1] else None,
            f"mean_abs_lon_err_{last}": float(abs_lon4[i] / s_has[i, -1]) if s_has[i, -1] else None,
            "running_evaluated": int(c_ev[i]),
            "running_accuracy": float(c_cor[i] / c_ev[i]) if c_ev[i] else None,
            f"running_lon_rmse_{last}": rmse(c_lon[i, -1], c_has[i, -1]),
            "running_parse_failures": int(c_pf[i]),
        }
        for j, key in enumerate(keys):
            m[f"running_lat_rmse_{key}"] = rmse(c_lat[i, j], c_has[i, j])
        out.append(m)
    return out
