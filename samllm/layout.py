"""A Foxglove layout for samllm's MCAP files (`samllm layout > samllm.json`, then Layouts > Import from file).

Four panels, all on channels samllm writes: a 3D panel on `/scene` (the vehicles and lanes of the converted
recording) and `/samllm/prediction/scene` (predicted and true 4 s paths) with display frame `map`; a Plot of
the running errors in `/samllm/metrics`; a Log panel on `/samllm/reasoning` (the LLM's chain of thought;
the channel exists only in LLM replays); a Raw Messages panel on `/samllm/prediction`.

The panel type names and config keys are those of Foxglove's built-in panels ("3D", "Plot", "RosOut" is the
Log panel's legacy id, "RawMessages"); keys a panel does not know are ignored by Foxglove, missing ones take
the panel's defaults.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from samllm.errors import SamllmError, SourceError
from samllm.foxglove import FRAME_ID
from samllm.store import channels
from samllm.timegrid import DEFAULT as DEFAULT_GRID
from samllm.timegrid import TimeGrid

# The topics are declared once, in samllm.store.channels.
SCENE_TOPIC = channels.SCENE.topic
PREDICTION_TOPIC = channels.PREDICTION.topic
PREDICTION_SCENE_TOPIC = channels.PREDICTION_SCENE.topic
REASONING_TOPIC = channels.REASONING.topic
METRICS_TOPIC = channels.METRICS.topic

_LAT_COLOURS = ("#4e98e2", "#f5774d", "#f7df71", "#5cd6a9")  # one per evaluation time (EVAL_POINTS)
_LON_COLOUR = "#dc4dff"


def plotted_metrics(grid: TimeGrid = DEFAULT_GRID) -> tuple[tuple[str, str, str], ...]:
    """The /samllm/metrics fields plotted (metres; see schemas/samllm_metrics.json) for replays cut on
    `grid`, with their legend labels and colours: the lateral RMSE at each evaluation time and the
    longitudinal RMSE at the last, named as replay names them (samllm.timegrid.time_key)."""
    times, keys = grid.eval_times(), grid.eval_keys()
    out = [
        (f"running_lat_rmse_{k}", f"lateral RMSE at {t:g} s (m)", _LAT_COLOURS[i % len(_LAT_COLOURS)])
        for i, (t, k) in enumerate(zip(times, keys, strict=True))
    ]
    out.append((f"running_lon_rmse_{keys[-1]}", f"longitudinal RMSE at {times[-1]:g} s (m)", _LON_COLOUR))
    return tuple(out)


#: The fields plotted on the default grid (running_lat_rmse_1s .. _4s, running_lon_rmse_4s).
PLOTTED_METRICS = plotted_metrics()


def _three_d_panel(target: tuple[float, float] = (0.0, 0.0), distance: float = 250.0) -> dict[str, Any]:
    """The 3D panel: the scene and the predicted paths from above, in the `map` frame, the camera aimed at
    `target` (map x, y in m) from `distance` m."""
    return {
        "followTf": FRAME_ID,  # the display frame: everything samllm draws is in `map`
        "followMode": "follow-none",
        "cameraState": {
            "perspective": False,
            "distance": round(float(distance), 1),
            "phi": 0.01,
            "thetaOffset": 0,
            "target": [round(float(target[0]), 2), round(float(target[1]), 2), 0],
            "targetOffset": [0, 0, 0],
            "targetOrientation": [0, 0, 0, 1],
            "fovy": 45,
            "near": 0.5,
            "far": 5000,
        },
        "scene": {"enableStats": False, "backgroundColor": "#15181d", "transforms": {"editable": False}},
        "transforms": {},
        "topics": {SCENE_TOPIC: {"visible": True}, PREDICTION_SCENE_TOPIC: {"visible": True}},
        "layers": {},
        "publish": {
            "type": "point",
            "poseTopic": "/move_base_simple/goal",
            "pointTopic": "/clicked_point",
            "poseEstimateTopic": "/initialpose",
        },
        "imageMode": {},
    }


def _plot_panel(grid: TimeGrid) -> dict[str, Any]:
    """The Plot panel: the running errors of `plotted_metrics(grid)` (m) over time."""
    return {
        "paths": [
            {
                "value": f"{METRICS_TOPIC}.{field}",
                "enabled": True,
                "timestampMethod": "receiveTime",
                "label": label,
                "color": colour,
            }
            for field, label, colour in plotted_metrics(grid)
        ],
        "foxglovePanelTitle": "running errors (m)",  # Foxglove reads a panel's title from this key
        "showLegend": True,
        "legendDisplay": "floating",
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "xAxisVal": "timestamp",
        "isSynced": True,
        "minYValue": 0,
    }


def road_view(x: Any, y: Any) -> tuple[tuple[float, float], float]:
    """(camera target, distance) that frames positions x, y (m, map frame): the centre of their extent, from
    a distance that shows all of it in the 45-degree view (at least 50 m)."""
    import numpy as np

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return (0.0, 0.0), 250.0
    x, y = x[ok], y[ok]
    span = max(float(x.max() - x.min()), float(y.max() - y.min()), 50.0)
    centre = (float(x.min() + x.max()) / 2, float(y.min() + y.max()) / 2)
    return centre, span * 1.2  # tan(22.5 deg) ~ 0.41: 1.2 x span frames the whole road with a margin


def foxglove_layout(
    target: tuple[float, float] = (0.0, 0.0), distance: float = 250.0, grid: TimeGrid = DEFAULT_GRID
) -> dict[str, Any]:
    """The layout as a dict (Foxglove's layout file format: configById, layout tree, globals); the 3D camera
    aims at `target` (map frame, m; `road_view` of a recording frames its road), the Plot panel shows the
    errors at `grid`'s evaluation times (the replay's: its metrics keys name them)."""
    log = {"searchTerms": [], "minLogLevel": 1, "topicToRender": REASONING_TOPIC}
    raw = {
        "topicPath": PREDICTION_TOPIC,
        "diffEnabled": False,
        "diffMethod": "custom",
        "diffTopicPath": "",
        "showFullMessageForDiff": False,
    }
    return {
        "configById": {
            "3D!samllm": _three_d_panel(target, distance),
            "Plot!samllm": _plot_panel(grid),
            "RosOut!samllm": log,
            "RawMessages!samllm": raw,
        },
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "first": "3D!samllm",
            "second": {
                "first": "Plot!samllm",
                "second": {
                    "first": "RosOut!samllm",
                    "second": "RawMessages!samllm",
                    "direction": "row",
                    "splitPercentage": 50,
                },
                "direction": "column",
                "splitPercentage": 40,
            },
            "direction": "row",
            "splitPercentage": 60,
        },
    }


def replay_grid(path: Path) -> TimeGrid | None:
    """The time grid of a replay MCAP (its `samllm.replay` record's sample_config), None for any other
    input, so `samllm layout --recording REPLAY` plots the keys that replay wrote.

    Raises:
        SourceError: the record's sample_config is not JSON or not a valid grid (naming the file).
    """
    from samllm import jsontext
    from samllm.store.mcap_reader import open_reader

    path = Path(path)
    if not (path.is_file() and path.suffix == ".mcap"):
        return None
    try:
        with open(path, "rb") as fh:
            meta = {m.name: dict(m.metadata) for m in open_reader(fh).iter_metadata()}
    except Exception:  # not an MCAP samllm can read: the recording's own loading reports it
        return None
    rec = meta.get(channels.REPLAY_METADATA)
    if rec is None or "sample_config" not in rec:
        return None
    cfg = jsontext.loads(rec["sample_config"], path, what=f"{channels.REPLAY_METADATA} sample_config")
    try:
        return TimeGrid.from_dict(cfg, f"{channels.REPLAY_METADATA} sample_config")
    except SamllmError as exc:
        raise SourceError(str(exc), path) from None


def layout_topics(layout: dict[str, Any]) -> dict[str, set[str]]:
    """Topic -> the message fields a layout reads from it (empty set: the whole message), for checks."""
    out: dict[str, set[str]] = {}
    for panel_id, cfg in layout["configById"].items():
        kind = panel_id.split("!", 1)[0]
        if kind == "3D":
            for topic in cfg.get("topics", {}):
                out.setdefault(topic, set())
        elif kind == "Plot":
            for p in cfg.get("paths", []):
                topic, _, field = p["value"].partition(".")
                out.setdefault(topic, set()).add(field)
        elif kind == "RosOut":
            out.setdefault(cfg["topicToRender"], set())
        elif kind == "RawMessages":
            out.setdefault(cfg["topicPath"], set())
    return out


def layout_text(
    target: tuple[float, float] = (0.0, 0.0), distance: float = 250.0, grid: TimeGrid = DEFAULT_GRID
) -> str:
    """The layout as the JSON text Foxglove imports."""
    return json.dumps(foxglove_layout(target, distance, grid), indent=2) + "\n"
