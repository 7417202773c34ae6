"""The replay's output channels: predictions, their scene, the reasoning log and running metrics.

Messages are grouped per time stamp (all predictions made at one instant in one message per channel), so a
stream replay of a whole recording costs one message per stamp, not one per vehicle.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from importlib import resources
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from samllm import foxglove
from samllm.store.json_rows import json_values, template
from samllm.vocab import INTENTION_NAMES

INTENTION_LABELS = INTENTION_NAMES
# Predicted path colours by intention (keep white-grey, left red, right blue), unparsed magenta.
PATH_COLOURS = (
    '{"r":0.9,"g":0.9,"b":0.9,"a":1}',
    '{"r":0.95,"g":0.2,"b":0.2,"a":1}',
    '{"r":0.2,"g":0.5,"b":1.0,"a":1}',
    '{"r":1.0,"g":0.0,"b":1.0,"a":1}',
)
TRUTH_COLOUR = '{"r":0.2,"g":0.9,"b":0.3,"a":0.9}'


def schema_text(name: str) -> str:
    """A samllm channel schema shipped in schemas/ (samllm_prediction, samllm_metrics)."""
    return resources.files("samllm.schemas").joinpath(f"{name}.json").read_text(encoding="utf-8")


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


_PREDICTION = (
    '{"sample_id":{{sid}},"recording_id":{{rid}},"agent_id":{{agent}},"t0":{{t0}},"predictor":{{predictor}},'
    '"model":{{model}},"adapter_sha256":{{sha}},"format":{{fmt}},"intention":{{intention}},'
    '"intention_label":{{label}},"probs":{{probs}},"representation":{{rep}},"sam_params":{{sam}},'
    '"points":{{points}},"target_frame":{"origin_x":{{ox}},"origin_y":{{oy}},"yaw":{{yaw}}},'
    '"trajectory":{{traj}},"ground_truth":{{truth}},"true_intention":{{true_int}},"eval":{{eval}},'
    '"thought":{{thought}},"raw_text":{{raw}},"latency_ms":{{lat}},"tokens":{{tokens}},"parse_ok":{{ok}},'
    '"parse_reason":{{reason}},"attempts":{{attempts}}}'
)


def prediction_texts(
    recording_id: str,
    sample_ids: pa.ChunkedArray,
    agent: np.ndarray,
    t0: np.ndarray,
    preds: list,
    desc: dict[str, Any],
    ox: np.ndarray,
    oy: np.ndarray,
    yaw: np.ndarray,
    path_t: np.ndarray,
    px: np.ndarray,
    py: np.ndarray,
    tx: np.ndarray,
    ty: np.ndarray,
    al: dict[str, np.ndarray],
    lat_err: np.ndarray,
    lon_err: np.ndarray,
) -> list[str]:
    """The JSON text of each prediction as in schemas/samllm_prediction.json, built column-wise in Arrow
    (one json.dumps per prediction made a stream replay of a whole recording several times slower)."""
    n = len(preds)
    if n == 0:
        return []
    intent = al["intent_pred"]
    probs = np.array([p.probs if p.probs else [np.nan] * 3 for p in preds], dtype=float).reshape(n, 3)
    has_probs = np.isfinite(probs).all(axis=1)
    sam = al["sam"]
    has_sam = np.isfinite(sam).all(axis=1)
    has_path = np.isfinite(px).all(axis=1) & np.isfinite(py).all(axis=1)
    has_truth = np.isfinite(tx).all(axis=1) & np.isfinite(ty).all(axis=1)
    ev = al["evaluated"]
    t_text = pa.scalar("[" + ",".join(json.dumps(float(v)) for v in path_t) + "]")
    e_text = pa.scalar("[" + ",".join(json.dumps(float(v)) for v in al["eval_t"]) + "]")
    # Answer points may differ in number between rows (4 or 20) or be absent.
    pts_rows = [
        np.asarray(p.points, dtype=float).reshape(-1, 2) if p.points is not None else np.zeros((0, 2))
        for p in preds
    ]
    counts = np.array([len(r) for r in pts_rows], dtype=np.int32)
    flat = np.concatenate(pts_rows) if counts.sum() else np.zeros((0, 2))
    pair = template("[{{x}},{{y}}]", x=_floats(flat[:, 0], 3), y=_floats(flat[:, 1], 3))
    pts = pa.ListArray.from_arrays(pa.array(np.r_[0, np.cumsum(counts)].astype(np.int32)), pair)
    points = _opt(
        np.array([p.points is not None for p in preds]),
        pc.binary_join_element_wise("[", pc.binary_join(pts, ","), "]", ""),
    )
    cols = {
        "sid": json_values(sample_ids),
        "rid": pa.scalar(json.dumps(recording_id)),
        "agent": _ints(agent),
        "t0": _floats(t0),
        "predictor": _const(desc.get("predictor")),
        "model": _const(desc.get("model")),
        "sha": _const(desc.get("adapter_sha256")),
        "fmt": _const(desc.get("format")),
        "intention": _ints(intent, null_below=0),
        "label": _strings([INTENTION_LABELS[i] if i >= 0 else None for i in intent.tolist()]),
        "probs": _opt(
            has_probs,
            template(
                '{"keep":{{a}},"left":{{b}},"right":{{c}}}',
                a=_floats(probs[:, 0], 5),
                b=_floats(probs[:, 1], 5),
                c=_floats(probs[:, 2], 5),
            ),
        ),
        "rep": _strings([p.representation for p in preds]),
        "sam": _opt(
            has_sam,
            template(
                '{"W":{{w}},"D":{{d}},"v0":{{v}},"dvx":{{x}}}',
                w=_floats(sam[:, 0], 4),
                d=_floats(sam[:, 1], 4),
                v=_floats(sam[:, 2], 4),
                x=_floats(sam[:, 3], 4),
            ),
        ),
        "points": points,
        "ox": _floats(ox),
        "oy": _floats(oy),
        "yaw": _floats(yaw),
        "traj": _opt(
            has_path,
            template('{"t":{{t}},"x":{{x}},"y":{{y}}}', t=t_text, x=array_texts(px), y=array_texts(py)),
        ),
        "truth": _opt(
            has_truth,
            template('{"t":{{t}},"x":{{x}},"y":{{y}}}', t=t_text, x=array_texts(tx), y=array_texts(ty)),
        ),
        "true_int": _ints(al["intent_true"], null_below=0),
        "eval": _opt(
            ev,
            template(
                '{"t":{{t}},"pred_x":{{px}},"pred_y":{{py}},"true_x":{{tx}},"true_y":{{ty}},"lat_err":{{le}},"lon_err":{{oe}}}',
                t=e_text,
                px=array_texts(al["pred_eval"][..., 0], 4),
                py=array_texts(al["pred_eval"][..., 1], 4),
                tx=array_texts(al["true_eval"][..., 0], 4),
                ty=array_texts(al["true_eval"][..., 1], 4),
                le=array_texts(lat_err, 4),
                oe=array_texts(lon_err, 4),
            ),
        ),
        "thought": _strings([p.thought for p in preds]),
        "raw": _strings([p.raw_text for p in preds]),
        "lat": _floats(np.array([p.latency_s * 1000 for p in preds]), 4),
        "tokens": _ints(np.array([p.tokens for p in preds])),
        "ok": pa.array(["true" if p.parse_ok else "false" for p in preds]),
        "reason": _strings([p.parse_reason for p in preds]),
        "attempts": _ints(np.array([getattr(p, "attempts", 1) for p in preds])),
    }
    return template(_PREDICTION, **cols).to_pylist()


def _line_text(points: pa.Array, colour: pa.Array | pa.Scalar, thickness: float) -> pa.Array:
    return template(
        '{"type":0,"pose":{"position":{"x":0,"y":0,"z":0},"orientation":{"x":0,"y":0,"z":0,"w":1}},'
        '"thickness":'
        + repr(thickness)
        + ',"scale_invariant":false,"points":[{{p}}],"color":{{c}},"colors":[],'
        '"indices":[]}',
        p=points,
        c=colour,
    )


def scene_texts(
    ns: np.ndarray,
    agent: np.ndarray,
    lifetime_ns: int,
    px: np.ndarray,
    py: np.ndarray,
    tx: np.ndarray,
    ty: np.ndarray,
    intent: np.ndarray,
    preds: list,
    ox: np.ndarray,
    oy: np.ndarray,
) -> list[str]:
    """One SceneEntity text per prediction: the predicted path coloured by intention (none when the answer
    gave no path), the true path where known, and a label over the vehicle."""
    n = len(preds)
    if n == 0:
        return []
    has_path = np.isfinite(px).all(axis=1)
    has_truth = np.isfinite(tx).all(axis=1)
    colour_idx = np.where(intent >= 0, intent, 3)
    colour = pc.take(pa.array(PATH_COLOURS), pa.array(colour_idx))
    path = _line_text(pa.array(point_texts(np.nan_to_num(px), np.nan_to_num(py), 0.3)), colour, 0.35)
    truth = _line_text(
        pa.array(point_texts(np.nan_to_num(tx), np.nan_to_num(ty), 0.2)), pa.scalar(TRUTH_COLOUR), 0.18
    )
    path = pc.if_else(pa.array(has_path), path, "")
    truth = pc.if_else(pa.array(has_truth), truth, "")
    sep = pc.if_else(pa.array(has_path & has_truth), ",", "")
    labels = [
        f"{int(a)}: {INTENTION_LABELS[i] if i >= 0 else 'unparsed'}"
        + (f" {max(p.probs):.2f}" if p.probs else "")
        for a, i, p in zip(agent.tolist(), intent.tolist(), preds, strict=True)
    ]
    from samllm.foxglove import time_json_column

    return template(
        '{"timestamp":{{ts}},"frame_id":"'
        + foxglove.FRAME_ID
        + '","id":"prediction/{{aid}}","lifetime":'
        + foxglove.time_json(lifetime_ns)
        + ',"frame_locked":false,"metadata":[],"arrows":[],"cubes":[],'
        '"spheres":[],"cylinders":[],"lines":[{{path}}{{sep}}{{truth}}],"triangles":[],"texts":[{"pose":'
        '{"position":{"x":{{lx}},"y":{{ly}},"z":4.2},"orientation":{"x":0,"y":0,"z":0,"w":1}},"billboard":true,'
        '"font_size":13,"scale_invariant":true,"color":{{colour}},"text":{{label}}}],"models":[]}',
        ts=time_json_column(ns),
        aid=pa.array(agent).cast(pa.string()),
        path=path,
        sep=sep,
        truth=truth,
        lx=_floats(ox, 2),
        ly=_floats(oy, 2),
        colour=colour,
        label=_strings(labels),
    ).to_pylist()


def log_texts(ns: np.ndarray, agent: np.ndarray, preds: list) -> list[str | None]:
    """foxglove.Log (level INFO) text per prediction that has a chain of thought, else None."""
    out: list[str | None] = []
    for t, a, p in zip(ns.tolist(), agent.tolist(), preds, strict=True):
        if p.thought:
            out.append(
                json.dumps(
                    {
                        "timestamp": json.loads(foxglove.time_json(t)),
                        "level": 2,
                        "message": p.thought,
                        "name": f"samllm/agent/{a}",
                        "file": "",
                        "line": 0,
                    },
                    separators=(",", ":"),
                )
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
) -> list[dict[str, Any]]:
    """Per stamp: counts, this stamp's mean absolute 4 s errors, and running accuracy/RMSE so far.

    Args:
        stamp_of: (n,) stamp index of each prediction (sorted ascending).
        evaluated: (n,) prediction has a known future; correct: (n,) intention right (evaluated only).
        lat_err, lon_err: (n, k) errors at the evaluation times (NaN where unknown).
        parse_fail: (n,) the answer did not parse.
    """
    k = lat_err.shape[1]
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
            "mean_abs_lat_err_4s": float(abs_lat4[i] / s_has[i, -1]) if s_has[i, -1] else None,
            "mean_abs_lon_err_4s": float(abs_lon4[i] / s_has[i, -1]) if s_has[i, -1] else None,
            "running_evaluated": int(c_ev[i]),
            "running_accuracy": float(c_cor[i] / c_ev[i]) if c_ev[i] else None,
            "running_lon_rmse_4s": rmse(c_lon[i, -1], c_has[i, -1]),
            "running_parse_failures": int(c_pf[i]),
        }
        for j in range(k):
            m[f"running_lat_rmse_{j + 1}s"] = rmse(c_lat[i, j], c_has[i, j])
        out.append(m)
    return out
