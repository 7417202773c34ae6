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
from typing import Any

from samllm.foxglove import FRAME_ID
from samllm.store import channels

# The topics are declared once, in samllm.store.channels.
SCENE_TOPIC = channels.SCENE.topic
PREDICTION_TOPIC = channels.PREDICTION.topic
PREDICTION_SCENE_TOPIC = channels.PREDICTION_SCENE.topic
REASONING_TOPIC = channels.REASONING.topic
METRICS_TOPIC = channels.METRICS.topic

#: The /samllm/metrics fields plotted (metres; see schemas/samllm_metrics.json), with their legend labels.
PLOTTED_METRICS: tuple[tuple[str, str, str], ...] = (
    ("running_lat_rmse_1s", "lateral RMSE at 1 s (m)", "#4e98e2"),
    ("running_lat_rmse_2s", "lateral RMSE at 2 s (m)", "#f5774d"),
    ("running_lat_rmse_3s", "lateral RMSE at 3 s (m)", "#f7df71"),
    ("running_lat_rmse_4s", "lateral RMSE at 4 s (m)", "#5cd6a9"),
    ("running_lon_rmse_4s", "longitudinal RMSE at 4 s (m)", "#dc4dff"),
)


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


def _plot_panel() -> dict[str, Any]:
    """The Plot panel: the running errors of PLOTTED_METRICS (m) over time."""
    return {
        "paths": [
            {
                "value": f"{METRICS_TOPIC}.{field}",
                "enabled": True,
                "timestampMethod": "receiveTime",
                "label": label,
                "color": colour,
            }
            for field, label, colour in PLOTTED_METRICS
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


def foxglove_layout(target: tuple[float, float] = (0.0, 0.0), distance: float = 250.0) -> dict[str, Any]:
    """The layout as a dict (Foxglove's layout file format: configById, layout tree, globals); the 3D camera
    aims at `target` (map frame, m; `road_view` of a recording frames its road)."""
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
            "Plot!samllm": _plot_panel(),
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


def layout_text(target: tuple[float, float] = (0.0, 0.0), distance: float = 250.0) -> str:
    """The layout as the JSON text Foxglove imports."""
    return json.dumps(foxglove_layout(target, distance), indent=2) + "\n"
