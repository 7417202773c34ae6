"""Foxglove scene drawing (JSON encoding): the one builder of `foxglove.SceneEntity` texts and its parts
(lines, labels, the SceneUpdate around them), the vehicles and lanes of a recording, Foxglove times.

Foxglove's JSON encoding writes times as `{"sec", "nsec"}` (protobuf uses seconds/nanos, ROS 2 sec/nanosec;
a JSON schema does not catch the wrong names, the tests do). Everything is drawn in frame `map`, the display
frame, so the 3D panel needs no transform.
"""

from __future__ import annotations

import json
from typing import TypeAlias

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from samllm.json_rows import json_values, template

FRAME_ID = "map"
CLASS_COLOURS = {  # r, g, b, a
    "car": (0.20, 0.55, 0.95, 0.85),
    "truck": (0.98, 0.60, 0.15, 0.85),
    "bus": (0.85, 0.30, 0.85, 0.85),
    "van": (0.30, 0.80, 0.70, 0.85),
    "motorcycle": (0.95, 0.25, 0.30, 0.85),
}
DEFAULT_COLOUR = (0.6, 0.6, 0.6, 0.85)
CLASS_HEIGHTS = {"car": 1.5, "truck": 3.6, "bus": 3.2, "van": 2.2, "motorcycle": 1.4}
DEFAULT_HEIGHT = 1.6


def time_json(ns: int) -> str:
    """Foxglove JSON time `{"sec":..,"nsec":..}` for a time in nanoseconds."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return f'{{"sec":{sec},"nsec":{nsec}}}'


def time_json_column(ns: np.ndarray) -> pa.Array:
    sec, nsec = np.divmod(ns.astype(np.int64), 1_000_000_000)
    return template('{"sec":{{s}},"nsec":{{n}}}', s=json_values(pa.array(sec)), n=json_values(pa.array(nsec)))


#: JSON text per row (an Arrow string array) or shared by every row (a str or Arrow scalar).
Part: TypeAlias = pa.Array | pa.ChunkedArray | pa.Scalar | str
IDENTITY_POSE = '{"position":{"x":0,"y":0,"z":0},"orientation":{"x":0,"y":0,"z":0,"w":1}}'
ZERO_TIME = '{"sec":0,"nsec":0}'
_ENTITY = (
    '{"timestamp":{{ts}},"frame_id":"'
    + FRAME_ID
    + '","id":{{id}},"lifetime":{{lifetime}},"frame_locked":false,'
    '"metadata":[{{metadata}}],"arrows":[],"cubes":[{{cubes}}],"spheres":[],"cylinders":[],"lines":[{{lines}}],'
    '"triangles":[],"texts":[{{texts}}],"models":[]}'
)


def _part(value: Part) -> pa.Array | pa.ChunkedArray | pa.Scalar:
    return pa.scalar(value) if isinstance(value, str) else value


def entity_texts(
    ts: Part,
    ids: Part,
    lifetime: Part = ZERO_TIME,
    metadata: Part = "",
    cubes: Part = "",
    lines: Part = "",
    texts: Part = "",
) -> pa.Array:
    """`foxglove.SceneEntity` JSON texts in frame `map`, one per row: the one builder of every entity samllm
    draws (vehicles, lane markings, predicted paths), so all carry the same fields in the same order.

    Every argument is JSON text, per row (an Arrow string array) or shared (a str): `ts` and `lifetime` are
    Foxglove times (`time_json`; a zero lifetime never expires), `ids` a JSON string; `metadata`, `cubes`,
    `lines` and `texts` the comma-joined elements of those lists ("" for none).
    """
    parts = {"ts": ts, "id": ids, "lifetime": lifetime, "metadata": metadata}
    parts.update(cubes=cubes, lines=lines, texts=texts)
    out = template(_ENTITY, **{k: _part(v) for k, v in parts.items()})
    # All-shared arguments (the lanes entity) give a scalar: one entity all the same.
    return pa.array([out.as_py()]) if isinstance(out, pa.Scalar) else out


def scene_update_text(entities: str, delete_all_at: str | None = None) -> str:
    """A `foxglove.SceneUpdate` JSON text of comma-joined entity texts; `delete_all_at` (a `time_json`)
    first deletes every entity drawn before (a full redraw), None keeps them (they expire by lifetime)."""
    deletions = "" if delete_all_at is None else f'{{"timestamp":{delete_all_at},"type":1,"id":""}}'
    return f'{{"deletions":[{deletions}],"entities":[{entities}]}}'


def line_texts(points: Part, colour: Part, thickness: float) -> pa.Array | pa.Scalar:
    """Line-strip primitives (`foxglove.LinePrimitive`, type 0) through `points` (comma-joined Point3 JSON)
    in frame `map`, one colour (`{"r","g","b","a"}` JSON) each; `thickness` in m."""
    return template(
        '{"type":0,"pose":' + IDENTITY_POSE + ',"thickness":' + repr(thickness) + ',"scale_invariant":false,'
        '"points":[{{p}}],"color":{{c}},"colors":[],"indices":[]}',
        p=_part(points),
        c=_part(colour),
    )


def label_texts(x: Part, y: Part, z: Part, text: Part, colour: Part, font_size: int) -> pa.Array:
    """Billboard text primitives (`foxglove.TextPrimitive`) at map-frame (x, y, z) (m, JSON numbers), a
    fixed on-screen `font_size` (px); `text` is JSON strings."""
    return template(
        '{"pose":{"position":{"x":{{x}},"y":{{y}},"z":{{z}}},"orientation":{"x":0,"y":0,"z":0,"w":1}},'
        '"billboard":true,"font_size":' + str(int(font_size)) + ',"scale_invariant":true,"color":{{c}},'
        '"text":{{t}}}',
        x=_part(x),
        y=_part(y),
        z=_part(z),
        t=_part(text),
        c=_part(colour),
    )


_CUBE = (
    '{"pose":{"position":{"x":{{x}},"y":{{y}},"z":{{hz}}},"orientation":{"x":0,"y":0,"z":{{qz}},"w":{{qw}}}},'
    '"size":{"x":{{l}},"y":{{w}},"z":{{h}}},"color":{{colour}}}'
)
_WHITE = '{"r":1,"g":1,"b":1,"a":1}'


def vehicle_entities(tracks: pa.Table, agent_class: dict[int, str], ns: np.ndarray) -> pa.Array:
    """One `foxglove.SceneEntity` JSON text per track row: a box sized and yawed like the vehicle, coloured by
    class, and a label "id L<lane>" above it.

    Args:
        tracks: rows in the unified `tracks` schema.
        agent_class: agent id -> class.
        ns: the row's time in nanoseconds (log time).
    """
    agent = tracks.column("agent_id").to_numpy()
    ids = np.fromiter(agent_class.keys(), dtype=np.int64, count=len(agent_class))
    classes = list(agent_class.values())
    order = np.argsort(ids)
    pos = order[np.searchsorted(ids[order], agent)]
    cls_names = sorted(set(classes))
    cls_idx = np.array([cls_names.index(c) for c in classes], dtype=np.int32)[pos]
    colours = pa.array(
        ['{{"r":{},"g":{},"b":{},"a":{}}}'.format(*CLASS_COLOURS.get(c, DEFAULT_COLOUR)) for c in cls_names]
    )
    heights = np.array([CLASS_HEIGHTS.get(c, DEFAULT_HEIGHT) for c in cls_names])[cls_idx]
    cls_json = pa.array([json.dumps(c) for c in cls_names])
    heading = tracks.column("heading").to_numpy()
    lane = tracks.column("lane_id")
    lane_text = pc.fill_null(lane.cast(pa.string()), "-")
    agent_text = pa.array(agent).cast(pa.string())
    label = pc.binary_join_element_wise(
        pa.scalar('"'), agent_text, pa.scalar(" L"), lane_text, pa.scalar('"'), ""
    )
    x, y = json_values(tracks.column("x"), 3), json_values(tracks.column("y"), 3)
    cubes = template(
        _CUBE,
        x=x,
        y=y,
        hz=json_values(pa.array(heights / 2), 3),
        qz=json_values(pa.array(np.sin(heading / 2)), 5),
        qw=json_values(pa.array(np.cos(heading / 2)), 5),
        l=json_values(tracks.column("length"), 3),
        w=json_values(tracks.column("width"), 3),
        h=json_values(pa.array(heights), 3),
        colour=pc.take(colours, pa.array(cls_idx)),
    )
    metadata = template(
        '{"key":"class","value":{{cls}}},{"key":"lane_id","value":{{lane_s}}}',
        cls=pc.take(cls_json, pa.array(cls_idx)),
        lane_s=pc.binary_join_element_wise(pa.scalar('"'), lane_text, pa.scalar('"'), ""),
    )
    return entity_texts(
        time_json_column(ns),
        pc.binary_join_element_wise(pa.scalar('"agent/'), agent_text, pa.scalar('"'), ""),
        metadata=metadata,
        cubes=cubes,
        texts=label_texts(x, y, json_values(pa.array(heights + 1.0), 3), label, _WHITE, 14),
    )


#: At most this many marking points in the drawn scene, all markings together: the scene is re-sent with every
#: frame, so a 2M-point polyline made 35 GB of JSON. Longer markings are drawn through evenly spaced points
#: (the tables keep every point).
MAX_SCENE_MARKING_POINTS = 20_000


def _drawn(xs: list, ys: list, cap: int) -> tuple[list, list]:
    """At most `cap` (>= 2) points of a polyline, evenly spaced, first and last kept."""
    if len(xs) <= cap:
        return xs, ys
    idx = np.unique(np.linspace(0, len(xs) - 1, cap).round().astype(np.int64))
    return [xs[i] for i in idx], [ys[i] for i in idx]


def lane_entity_template(lanes: pa.Table) -> str:
    """The lane markings as one SceneEntity JSON text with a `{{ts}}` placeholder for its timestamp.

    Solid lines for the outer markings of each carriageway, thinner lines for markings between lanes; at
    most MAX_SCENE_MARKING_POINTS points in all.
    """
    lines = []
    seen: set[tuple] = set()
    rows = lanes.to_pylist()
    cap = max(2, MAX_SCENE_MARKING_POINTS // max(1, 2 * len(rows)))
    outer: dict[int, set[int]] = {}
    for r in rows:
        c = r["carriageway"]
        outer.setdefault(c, set()).update({r["lane_id"]})
    for r in rows:
        n_lanes = max(outer[r["carriageway"]])
        for side in ("left", "right"):
            xs, ys = r[f"{side}_marking_x"], r[f"{side}_marking_y"]
            key = (r["carriageway"], tuple(xs), tuple(ys))
            if key in seen:
                continue
            seen.add(key)
            is_outer = (side == "right" and r["lane_id"] == 1) or (side == "left" and r["lane_id"] == n_lanes)
            xs, ys = _drawn(xs, ys, cap)
            pts = ",".join(f'{{"x":{x:.3f},"y":{y:.3f},"z":0.02}}' for x, y in zip(xs, ys, strict=True))
            lines.append(
                line_texts(pts, '{"r":0.95,"g":0.95,"b":0.95,"a":1}', 0.25 if is_outer else 0.12).as_py()
            )
    return entity_texts("{{ts}}", '"lanes"', lines=",".join(lines))[0].as_py()
