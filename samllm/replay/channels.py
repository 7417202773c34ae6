"""The replay's output channels: predictions, their scene, the reasoning log and running metrics.

Messages are grouped per time stamp (all predictions made at one instant in one message per channel), so a
stream replay of a whole recording costs one message per stamp, not one per vehicle.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

import numpy as np
import pyarrow as pa

from samllm import foxglove
from samllm.store.json_rows import json_values, template

INTENTION_LABELS = ("keep", "left", "right")
# Predicted path colours by intention (keep white-grey, left red, right blue), unparsed magenta.
PATH_COLOURS = ('{"r":0.9,"g":0.9,"b":0.9,"a":1}', '{"r":0.95,"g":0.2,"b":0.2,"a":1}',
                '{"r":0.2,"g":0.5,"b":1.0,"a":1}', '{"r":1.0,"g":0.0,"b":1.0,"a":1}')  # fmt: skip
TRUTH_COLOUR = '{"r":0.2,"g":0.9,"b":0.3,"a":0.9}'


def schema_text(name: str) -> str:
    """A samllm channel schema shipped in schemas/ (samllm_prediction, samllm_metrics)."""
    return resources.files("samllm.schemas").joinpath(f"{name}.json").read_text(encoding="utf-8")


def point_texts(x: np.ndarray, y: np.ndarray, z: float) -> list[str]:
    """Per row of (n, k) x/y arrays, the JSON text of its k foxglove Point3s (vectorised formatting)."""
    n, k = x.shape
    pts = template('{"x":{{x}},"y":{{y}},"z":' + repr(z) + "}",
                   x=json_values(pa.array(x.ravel()), 2), y=json_values(pa.array(y.ravel()), 2)).to_pylist()  # fmt: skip
    return [",".join(pts[i * k : (i + 1) * k]) for i in range(n)]


def _line(points: str, colour: str, thickness: float) -> str:
    return (
        '{"type":0,"pose":{"position":{"x":0,"y":0,"z":0},"orientation":{"x":0,"y":0,"z":0,"w":1}},'
        f'"thickness":{thickness},"scale_invariant":false,"points":[{points}],"color":{colour},'
        '"colors":[],"indices":[]}'
    )


def scene_entity(ts: str, agent_id: int, lifetime_ns: int, path: str | None, truth: str | None, intention: int,
                 label: str, lx: float, ly: float) -> str:  # fmt: skip
    """One SceneEntity: the predicted path coloured by intention, the true path, a label over the vehicle."""
    life = foxglove.time_json(lifetime_ns)
    lines = [] if path is None else [_line(path, PATH_COLOURS[intention], 0.35)]
    if truth is not None:
        lines.append(_line(truth, TRUTH_COLOUR, 0.18))
    text = (
        f'{{"pose":{{"position":{{"x":{lx:.2f},"y":{ly:.2f},"z":4.2}},"orientation":{{"x":0,"y":0,"z":0,"w":1}}}},'
        f'"billboard":true,"font_size":13,"scale_invariant":true,"color":{PATH_COLOURS[intention]},'
        f'"text":{json.dumps(label)}}}'
    )
    return (
        f'{{"timestamp":{ts},"frame_id":"{foxglove.FRAME_ID}","id":"prediction/{agent_id}","lifetime":{life},'
        '"frame_locked":false,"metadata":[],"arrows":[],"cubes":[],"spheres":[],"cylinders":[],'
        f'"lines":[{",".join(lines)}],"triangles":[],"texts":[{text}],"models":[]}}'
    )


def log_message(ts: str, agent_id: int, text: str) -> bytes:
    """foxglove.Log (level INFO) holding one prediction's chain of thought."""
    return json.dumps(
        {"timestamp": json.loads(ts), "level": 2, "message": text, "name": f"samllm/agent/{agent_id}", "file": "", "line": 0},
        separators=(",", ":"),
    ).encode()


def running_metrics(stamp_of: np.ndarray, n_stamps: int, evaluated: np.ndarray, correct: np.ndarray,
                    lat_err: np.ndarray, lon_err: np.ndarray, parse_fail: np.ndarray) -> list[dict[str, Any]]:  # fmt: skip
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
