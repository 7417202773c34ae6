"""Every MCAP channel and metadata record samllm writes, declared once, as data.

Writers (`samllm.store.mcap_writer` for converted recordings, `samllm.replay` for replay outputs) register
these declarations; readers and the Foxglove layout take the topics from here. All channels are JSON with
JSON schemas: samllm's own schemas are generated from schemas/unified.json
(`samllm.store.channel_schemas`), Foxglove's are the shipped copies of its well-known schemas.
"""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

from samllm.store import channel_schemas as cs
from samllm.store.mcap_face import Channel, json_bytes, text_bytes

# --- a converted recording (samllm convert) ---
TRACKS = Channel(
    "/tracks",
    "samllm.TrackFrame",
    cs.track_frame_schema,  # registered with columns=: the recording's tracks columns
    text_bytes,
    "one message per frame with every agent's full state (lossless)",
)
AGENTS = Channel(
    "/agents",
    "samllm.Agents",
    partial(cs.table_message_schema, "agents"),
    text_bytes,
    "one message at t = 0 with every agents row",
)
LANES = Channel(
    "/lanes",
    "samllm.Lanes",
    partial(cs.table_message_schema, "lanes"),
    text_bytes,
    "one message at t = 0 with every lanes row",
)
SCENE = Channel(
    "/scene",
    "foxglove.SceneUpdate",
    cs.foxglove_schema,
    text_bytes,
    "per frame: a cube and a label per vehicle, the lane markings (frame map)",
)

# --- a replay's own channels (samllm replay) ---
PREDICTION = Channel(
    "/samllm/prediction",
    "samllm.Predictions",
    cs.message_schema,
    text_bytes,
    "the predictions made at one stamp, one item per target",
)
PREDICTION_SCENE = Channel(
    "/samllm/prediction/scene",
    "foxglove.SceneUpdate",
    cs.foxglove_schema,
    text_bytes,
    "predicted paths coloured by intention, true paths, a label per target",
)
REASONING = Channel(
    "/samllm/reasoning",
    "foxglove.Log",
    cs.foxglove_schema,
    json_bytes,
    "each prediction's chain of thought (only where a predictor gives one)",
)
METRICS = Channel(
    "/samllm/metrics",
    "samllm.Metrics",
    cs.message_schema,
    json_bytes,
    "this stamp's errors and the running accuracy and RMSEs",
)

#: In the order each writer registers them (the order of the channel records in the file).
RECORDING_CHANNELS = (TRACKS, AGENTS, LANES, SCENE)
REPLAY_CHANNELS = (PREDICTION, PREDICTION_SCENE, REASONING, METRICS)
#: What a replay writes itself: left out when its input is an earlier replay, so a replay of a replay
#: holds one set of predictions (the new predictor's), not two under the same channels.
REPLAY_TOPIC_PREFIX = "/samllm/"

# --- metadata records (every value JSON text, samllm.store.metadata) ---
RECORDING_METADATA = "samllm.recording"  # the recordings row
SCHEMA_METADATA = "samllm.schema"  # schema name, version, tracks columns, the time convention
REPLAY_METADATA = "samllm.replay"  # predictor, model, adapter, configs, mode, schema version


def by_topic(topic: str) -> Channel:
    """The declaration of `topic` (KeyError naming the known topics otherwise)."""
    for c in RECORDING_CHANNELS + REPLAY_CHANNELS:
        if c.topic == topic:
            return c
    known = ", ".join(c.topic for c in RECORDING_CHANNELS + REPLAY_CHANNELS)
    raise KeyError(f"samllm writes no channel {topic!r}; its channels are {known}")


#: Copies of samllm's own message schemas in schemas/ for readers without samllm: file -> channel.
SHIPPED = {"samllm_prediction.json": PREDICTION, "samllm_metrics.json": METRICS}


def shipped_text(channel: Channel) -> str:
    """The text of a shipped copy (indented, one trailing newline), as `write_shipped` writes it."""
    return json.dumps(json.loads(channel.schema_text()), indent=2) + "\n"


def write_shipped(folder: Path | str) -> list[Path]:
    """Rewrite the shipped copies (SHIPPED) in `folder` (the repository's schemas/) from unified.json:
    `python -c 'import samllm.store.channels as c; c.write_shipped("schemas")'` after editing it."""
    out = []
    for file, channel in SHIPPED.items():
        path = Path(folder) / file
        path.write_text(shipped_text(channel), encoding="utf-8")
        out.append(path)
    return out
