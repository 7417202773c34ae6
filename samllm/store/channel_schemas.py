"""JSON schemas (draft 2020-12) of samllm's own MCAP channels, generated from schemas/unified.json.

`/tracks`, `/agents` and `/lanes` come from the recording tables; `/samllm/prediction` and `/samllm/metrics`
from the file's `messages` section (a prediction item is a row of the `predictions` table plus the replay's
context), so each message is defined once. schemas/samllm_prediction.json and samllm_metrics.json are
these schemas written out for readers without samllm (`samllm.store.channels.SHIPPED`).
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import Any

from samllm import schema

DRAFT = "https://json-schema.org/draft/2020-12/schema"
#: /samllm/metrics keys of an error at an evaluation time (samllm.timegrid.time_key names the time).
METRIC_AT_TIME = r"^(running_lat_rmse|running_lon_rmse|mean_abs_lat_err|mean_abs_lon_err)_[0-9]+(p[0-9]+)?s$"
# Per-frame fields of /tracks live at the message level; everything else of the tracks row is per agent.
FRAME_LEVEL = ("recording_id", "frame", "t")
#: Foxglove's JSON time (`sec`/`nsec`; protobuf's seconds/nanos would not be read).
TIME = {
    "type": "object",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
    "required": ["sec", "nsec"],
}
_PATH = {
    "type": "object",
    "description": "Points at times t (s after t0), map frame (m).",
    "properties": {k: {"type": "array", "items": {"type": "number"}} for k in ("t", "x", "y")},
    "required": ["t", "x", "y"],
}


@cache
def foxglove_schema(name: str) -> str:
    """The JSON schema of a Foxglove message (`foxglove.SceneUpdate`, `foxglove.Log`) as shipped in
    schemas/foxglove/ (one file per message, named by its type)."""
    file = name.removeprefix("foxglove.") + ".json"
    return resources.files("samllm.schemas").joinpath("foxglove", file).read_text(encoding="utf-8")


def _time_schema() -> dict:
    # The /tracks, /agents, /lanes schemas have always carried sec/nsec without the nsec maximum.
    return {
        "type": "object",
        "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
        "required": ["sec", "nsec"],
    }


def track_frame_schema(name: str, columns: list[str]) -> dict:
    """JSON schema `name` of a `/tracks` message for a recording holding `columns` of the tracks table."""
    agent_cols = [c for c in columns if c not in FRAME_LEVEL]
    row = schema.json_schema_for_rows(
        "tracks", agent_cols, "agent state", "One agent in one frame (map frame)."
    )
    row.pop("$schema")
    return {
        "$schema": DRAFT,
        "title": name,
        "description": f"Every agent's state in one frame, unified schema v{schema.version()}. "
        "Units in field descriptions.",
        "type": "object",
        "properties": {
            "timestamp": _time_schema(),
            "recording_id": {"type": "string"},
            "frame": {"type": "integer"},
            "t": {"type": "number", "description": "Time since the recording's first frame [s]."},
            "agents": {"type": "array", "items": row},
        },
        "required": ["timestamp", "recording_id", "frame", "t", "agents"],
    }


def table_message_schema(table: str, title: str) -> dict:
    """JSON schema `title` of a one-message channel holding every row of `table` under the key `table`."""
    cols = schema.field_names(table)
    row = schema.json_schema_for_rows(table, cols, table, schema.load()["tables"][table]["description"])
    row.pop("$schema")
    for f in schema.fields(table):
        if f["type"].startswith("list<"):
            row["properties"][f["name"]]["type"] = "array"
            row["properties"][f["name"]]["items"] = {"type": "number"}
    return {
        "$schema": DRAFT,
        "title": title,
        "type": "object",
        "properties": {"timestamp": _time_schema(), table: {"type": "array", "items": row}},
        "required": ["timestamp", table],
    }


def _property(f: dict[str, Any]) -> dict[str, Any]:
    """One field of unified.json as a JSON schema property (types, nullability, unit in the description)."""
    desc = f["description"] + (f" [{f['unit']}]" if f["unit"] else "")
    if f["type"] == "path":
        alts: list[dict] = [{"$ref": "#/$defs/path"}] + ([{"type": "null"}] if f["nullable"] else [])
        return {"description": desc, "oneOf": alts} if len(alts) > 1 else {"description": desc, **alts[0]}
    if "json" in f:
        prop = dict(f["json"])
    elif f["type"].startswith("list<"):
        prop = {"type": "array", "items": {"type": "number"}}
    else:
        prop = {"type": schema.json_type(f["type"])}
    if f["nullable"]:
        prop["type"] = [prop["type"], "null"]
    return {**prop, "description": desc}


def message_fields(name: str) -> list[dict[str, Any]]:
    """The fields of one message (or of one item of its list) of unified.json's `messages`, in order."""
    spec = schema.load()["messages"][name]
    out = []
    if "table" in spec:
        out += [f for f in schema.fields(spec["table"]) if f["name"] not in spec.get("omit", ())]
    return out + list(spec["fields"])


def _object(fields: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "type": "object",
        "properties": {f["name"]: _property(f) for f in fields},
        "required": [f["name"] for f in fields if not f.get("optional")],
    }


def message_schema(name: str) -> dict[str, Any]:
    """The JSON schema of message `name` (`samllm.Predictions`, `samllm.Metrics`) of unified.json."""
    spec = schema.load()["messages"][name]
    body = _object(message_fields(name))
    if "list" in spec:
        props: dict[str, Any] = {"timestamp": {"$ref": "#/$defs/time"}, spec["list"]: {"type": "array"}}
        props[spec["list"]]["items"] = body
        out: dict[str, Any] = {"type": "object", "properties": props, "required": ["timestamp", spec["list"]]}
    else:
        out = {
            "type": "object",
            "properties": {"timestamp": {"$ref": "#/$defs/time"}, **body["properties"]},
            "required": ["timestamp", *body["required"]],
            # Keys named by the evaluation times of the replay's grid (samllm.timegrid.time_key): another
            # horizon or gap gives other names (running_lat_rmse_1p5s .. _6s), numbers like the listed ones.
            "patternProperties": {METRIC_AT_TIME: {"type": ["number", "null"]}},
        }
    return {
        "$schema": DRAFT,
        "title": name,
        "description": f"{spec['description']} Unified schema v{schema.version()}.",
        "$defs": {"time": TIME, "path": _PATH},
        **out,
    }
